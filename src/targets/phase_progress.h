#pragma once
// Phase / progress labels for the GLC-Critic's heads (paper, "Phase-progress supervision").
// Progress is normalised elapsed time within each phase segment; in the final, incomplete
// phase of a failed episode elapsed time says nothing, so it comes from an external estimate
// when one is stored and is unknown (NaN, masked out of losses) otherwise.
#include <cstdint>
#include <vector>

namespace pace {

// phase: [T], -1 unknown. progress_external: [T] or empty. Returns progress [T].
// A segment is a maximal run of one phase value; within a completed segment of length n the
// frame at offset i gets (i + 1) / n, so the last frame of a completed phase is 1.
std::vector<float> progress_labels(const std::vector<int16_t>& phase, bool success,
                                   const std::vector<float>& progress_external);

// Indices t where phase[t] != phase[t-1] (both known): the first frame of a new phase.
std::vector<int64_t> phase_transitions(const std::vector<int16_t>& phase);
// Mask of frames t with |t - t0| <= radius for a transition t0 (Boundary MAE: radius 10).
std::vector<bool> boundary_mask(const std::vector<int16_t>& phase, int64_t radius);

}  // namespace pace
