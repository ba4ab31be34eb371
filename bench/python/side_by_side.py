#!/usr/bin/python3
"""The models of bench/critic/bench_critic.cpp and bench/policy/bench_policy.cpp, written
the way a Python PyTorch 1.13 user writes them (torch.nn modules, torch.optim.AdamW,
torch.nn.utils.clip_grad_norm_), timed at the same sizes and batch shapes (issue 14's
"same models written in Python PyTorch 1.13" side of the comparison).

    /usr/bin/python3 bench/python/side_by_side.py                 # 1 and 2 threads, 5 repeats
    /usr/bin/python3 bench/python/side_by_side.py --quick         # a few-second smoke run
    /usr/bin/python3 bench/python/side_by_side.py --json out.json --only 'BM_Critic'

Benchmark names and units are the C++ ones (without Google Benchmark's /real_time):
  BM_CriticTrainStage1/<threads>      frames/s  one AdamW step over every critic parameter but G_psi
  BM_CriticTrainStage2/<threads>      frames/s  forward of all, backward and step of G_psi only
  BM_CriticLabel/<threads>/<centres>  frames/s  labelling 16 episodes x 200 frames
  BM_TrainStep/<threads>/<steps>      chunks/s  a whole policy training run (FACD, batch 256)
  BM_Sample/<guidance>                ms/call   16 observations, K = 10 Euler steps, 1 thread
The numbers are medians over --repeats timed runs (each at least --min-time seconds) after
a warm-up. See bench/python/README.md for what mirrors the C++ and what cannot.
"""
import argparse
import json
import math
import os
import platform
import random
import re
import statistics
import sys
import time

OPENMP_BLAS_DIR = "/usr/lib/x86_64-linux-gnu/openblas-openmp"
REEXEC_MARK = "PACE_SIDE_BY_SIDE_REEXEC"


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", default="1,2", help="comma-separated torch.set_num_threads values (default 1,2)")
    p.add_argument("--repeats", type=int, default=5, help="timed runs per benchmark; the median is reported")
    p.add_argument("--min-time", type=float, default=0.5, help="seconds each timed run lasts at least (default 0.5)")
    p.add_argument("--warmup", type=int, default=2, help="untimed calls before the timed runs (default 2)")
    p.add_argument("--only", default="", help="regular expression over the benchmark names (re.search)")
    p.add_argument("--quick", action="store_true",
                   help="smoke run: 1 repeat of one call each, 1 warm-up, no 100-step policy runs")
    p.add_argument("--json", metavar="FILE", help="write the medians (and every run) to FILE")
    p.add_argument("--list", action="store_true", help="print the benchmark names and exit")
    p.add_argument("--blas", choices=["openmp", "system"], default="openmp",
                   help="openmp (default): re-execute with the OpenMP OpenBLAS the C++ executables load "
                        "(their DT_RPATH); system: whatever libblas.so.3 the alternatives select")
    p.add_argument("--malloc-like-cpp", action="store_true",
                   help="glibc malloc thresholds as src/nn/torch_runtime.cpp sets them (mmap 256 MiB, trim 512 MiB)")
    p.add_argument("--critic-temporal", choices=["encoder", "centre"], default="encoder",
                   help="encoder (default, idiomatic): nn.TransformerEncoder over all 2r+1 tokens, centre row "
                        "taken; centre: the C++ temporal_centre (last layer for the centre token only)")
    p.add_argument("--foreach", action="store_true", help="torch.optim.AdamW(foreach=True) (1.13 default: False)")
    args = p.parse_args(argv)
    args.thread_list = sorted({int(t) for t in args.threads.split(",") if t.strip()})
    if not args.thread_list or min(args.thread_list) < 1:
        p.error("--threads needs positive integers")
    if args.quick:
        args.repeats, args.min_time, args.warmup = 1, 0.0, 1
    return args


def maybe_reexec(args):
    """Same BLAS as the C++: LD_LIBRARY_PATH must be set before the process starts."""
    if os.environ.get(REEXEC_MARK):
        return
    env = dict(os.environ)
    changed = False
    if args.blas == "openmp" and os.path.isdir(OPENMP_BLAS_DIR):
        paths = [p for p in env.get("LD_LIBRARY_PATH", "").split(":") if p]
        if OPENMP_BLAS_DIR not in paths:
            env["LD_LIBRARY_PATH"] = ":".join([OPENMP_BLAS_DIR] + paths)
            changed = True
    if args.malloc_like_cpp:
        env["MALLOC_MMAP_THRESHOLD_"] = str(256 << 20)
        env["MALLOC_TRIM_THRESHOLD_"] = str(512 << 20)
        changed = True
    if changed:
        env[REEXEC_MARK] = "1"
        os.execve(sys.executable, [sys.executable] + sys.argv, env)


ARGS = parse_args()
if not ARGS.list:
    maybe_reexec(ARGS)

import torch  # noqa: E402  (after the re-execution: the BLAS is picked at load time)
import torch.nn as nn  # noqa: E402
import torch.nn.functional as Fn  # noqa: E402

# ---------------------------------------------------------------------------------------
# Shared building blocks (src/nn/)


def mlp(in_dim, hidden, out_dim):
    """nn::Mlp: Linear -> GELU -> ... -> Linear."""
    layers, prev = [], in_dim
    for h in hidden:
        layers += [nn.Linear(prev, h), nn.GELU()]
        prev = h
    layers.append(nn.Linear(prev, out_dim))
    return nn.Sequential(*layers)


def sinusoidal_embedding(positions, dim, max_period=10000.0):
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32) / half)
    angles = positions.float().reshape(-1, 1) * freqs.reshape(1, -1)
    return torch.cat([torch.sin(angles), torch.cos(angles)], 1)


def instruction_word_ids(instruction, vocab, max_words):
    """nn::instruction_word_ids: lower-cased alphanumeric words, FNV-1a 64 into 1..vocab."""
    ids = [0] * max_words
    words = [w for w in re.split(r"[^0-9A-Za-z]+", instruction.lower()) if w]
    for i, w in enumerate(words[:max_words]):
        h = 0xCBF29CE484222325
        for c in w.encode():
            h = ((h ^ c) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
        ids[i] = 1 + h % vocab
    return ids


class ObservationEncoder(nn.Module):
    """nn::ObservationEncoder on vector keys and the instruction: per key standardise -> MLP,
    instruction words -> Embedding, mean over the words present; concat -> Linear -> LayerNorm."""

    def __init__(self, key_dims, out_dim=64, vector_hidden=64, key_embed=64, vocab=1024, instruction_dim=16):
        super().__init__()
        self.keys = sorted(key_dims)
        self.branches = nn.ModuleDict()
        for k in self.keys:
            self.branches[k] = mlp(key_dims[k], [vector_hidden], key_embed)
            self.register_buffer(f"{k}_mean", torch.zeros(key_dims[k]))
            self.register_buffer(f"{k}_inv_std", torch.ones(key_dims[k]))
        self.instruction = nn.Embedding(vocab + 1, instruction_dim, padding_idx=0)
        self.project = nn.Linear(key_embed * len(self.keys) + instruction_dim, out_dim)
        self.norm = nn.LayerNorm(out_dim)

    @torch.no_grad()
    def fit_normalization(self, frames):
        for k in self.keys:
            x = frames[k].float()
            s = x.std(0).clamp_min(1e-2) if x.size(0) > 1 else torch.ones(x.size(1))
            getattr(self, f"{k}_mean").copy_(x.mean(0))
            getattr(self, f"{k}_inv_std").copy_(1.0 / s)

    def forward(self, obs, words):
        parts = [self.branches[k]((obs[k] - getattr(self, f"{k}_mean")) * getattr(self, f"{k}_inv_std"))
                 for k in self.keys]
        present = (words > 0).float().unsqueeze(2)
        parts.append((self.instruction(words) * present).sum(1) / present.sum(1).clamp_min(1.0))
        return self.norm(self.project(torch.cat(parts, 1)))


def encoder_parameters(key_dims, out_dim=64, vector_hidden=64, key_embed=64, vocab=1024, instruction_dim=16):
    """The encoder's parameter count from the config sizes alone (no module built)."""
    n = sum(d * vector_hidden + vector_hidden + vector_hidden * key_embed + key_embed for d in key_dims.values())
    n += (vocab + 1) * instruction_dim
    joint = key_embed * len(key_dims) + instruction_dim
    return n + joint * out_dim + out_dim + 2 * out_dim


def linear_parameters(i, o, bias=True):
    return i * o + (o if bias else 0)


def mlp_parameters(i, hidden, o):
    n, prev = 0, i
    for h in hidden:
        n += linear_parameters(prev, h)
        prev = h
    return n + linear_parameters(prev, o)


def count(module):
    return sum(p.numel() for p in module.parameters())


# ---------------------------------------------------------------------------------------
# GLC-Critic (src/critic/glc_critic.*, critic_config.h defaults)

CRITIC = dict(frame_dim=64, window_radius=8, temporal_layers=2, temporal_heads=4, temporal_ff=128, motion_dim=64,
              hidden_dim=64, phase_embed_dim=8, num_bins=201, base_hidden=128, correction_hidden=64, lam=1.0,
              alpha_z=0.5, alpha_p=1.0, lr=1e-3, stage2_lr=1e-3, weight_decay=1e-4, grad_clip=1.0, chunk_len=32,
              chunks_per_batch=8, eval_chunk_len=64, max_words=16, vocab=1024)
CRITIC_STATE_DIM, CRITIC_EPISODES, CRITIC_LENGTH = 32, 16, 200
CRITIC_TASKS = [4, 4]  # phases per task (two tasks)
CRITIC_EXPECTED_PARAMETERS = 186549  # the C++ log: "critic: full variant, 2 tasks, ... 186549 parameters"


class TaskHeads(nn.Module):
    def __init__(self, c, num_phases):
        super().__init__()
        h = c["hidden_dim"]
        self.num_phases = num_phases
        self.phase = nn.Linear(h, num_phases)                                     # W_z^k
        self.phase_embed = nn.Linear(num_phases, c["phase_embed_dim"], bias=False)  # E^k
        self.progress = nn.Linear(h + c["phase_embed_dim"], 1)                    # W_p^k
        self.correction = mlp(c["num_bins"] + num_phases + 1, [c["correction_hidden"]], 1)  # G_psi^k
        nn.init.zeros_(self.correction[-1].weight)
        nn.init.zeros_(self.correction[-1].bias)


class GlcCritic(nn.Module):
    def __init__(self, c, state_dim, tasks, temporal="encoder"):
        super().__init__()
        self.c, self.temporal_mode = c, temporal
        F, r = c["frame_dim"], c["window_radius"]
        self.encoder = ObservationEncoder({"state": state_dim}, out_dim=F, vocab=c["vocab"])
        self.base = mlp(F, [c["base_hidden"]], c["num_bins"])                   # F_theta
        self.register_buffer("bin_centres", torch.linspace(0.0, 1.0, c["num_bins"]))
        self.register_buffer("lam", torch.tensor(c["lam"]))
        offsets = torch.arange(-r, r + 1, dtype=torch.float32)
        self.positions = nn.Parameter(sinusoidal_embedding(offsets, F)[:, :F].clone())
        layer = nn.TransformerEncoderLayer(F, c["temporal_heads"], dim_feedforward=c["temporal_ff"], dropout=0.0,
                                           activation="gelu", batch_first=True)
        self.temporal = nn.TransformerEncoder(layer, c["temporal_layers"])
        self.motion = mlp(3 * F, [c["motion_dim"]], c["motion_dim"])            # MLP_m
        self.fuse = mlp(F + c["motion_dim"], [c["hidden_dim"]], c["hidden_dim"])  # MLP_p
        self.heads = nn.ModuleList([TaskHeads(c, k) for k in tasks])

    def correction_parameters(self):
        return [p for h in self.heads for p in h.correction.parameters()]

    def stage1_parameters(self):
        corr = {id(p) for p in self.correction_parameters()}
        return [p for p in self.parameters() if id(p) not in corr]

    def temporal_centre(self, x, pad):
        """The C++ temporal_centre: the last layer's query, attention and feed-forward for the
        centre token only (--critic-temporal centre)."""
        N, W, F = x.shape
        r = self.c["window_radius"]
        layers = list(self.temporal.layers)
        for li, layer in enumerate(layers):
            attn = layer.self_attn
            H = attn.num_heads
            d = F // H
            w, b = attn.in_proj_weight, attn.in_proj_bias
            if li + 1 < len(layers):
                q, k, v = Fn.linear(x, w, b).chunk(3, -1)
                rows = x
            else:
                rows = x[:, r]
                q = Fn.linear(rows, w[:F], b[:F]).unsqueeze(1)
                k, v = Fn.linear(x, w[F:], b[F:]).chunk(2, -1)
            Q = q.size(1)
            heads = lambda t: t.reshape(N, t.size(1), H, d).transpose(1, 2)  # noqa: E731
            scores = (heads(q) / math.sqrt(d)) @ heads(k).transpose(-2, -1)
            scores = scores.masked_fill(pad.view(N, 1, 1, W), float("-inf"))
            ctx = (scores.softmax(-1) @ heads(v)).transpose(1, 2).reshape(N, Q, F)
            att = attn.out_proj(ctx)
            if Q == 1 and li + 1 == len(layers):
                att = att.squeeze(1)
            y = layer.norm1(rows + att)
            x = layer.norm2(y + layer.linear2(Fn.gelu(layer.linear1(y))))
        return x

    def forward(self, inp):
        C, L, ctx = inp["chunks"], inp["chunk_len"], inp["context"]
        N = C * L
        r = self.c["window_radius"]
        W = 2 * r + 1
        f_all = self.encoder(inp["obs"], inp["words"])
        F = f_all.size(1)
        f_all = f_all.reshape(C, L + 2 * ctx, F)
        f_t = f_all[:, ctx:ctx + L].reshape(N, F)
        out = {}
        out["logits"] = self.base(f_t)                                                # eq (6)
        out["cost_raw"] = out["logits"].softmax(1) @ self.bin_centres
        # eq (3): windows of 2r+1 frames around every centre; keys outside the episode masked.
        span = f_all[:, ctx - r:ctx + L + r]
        windows = span.unfold(1, W, 1).permute(0, 1, 3, 2).reshape(N, W, F)
        pad = inp["outside"][:, ctx - r:ctx + L + r].unfold(1, W, 1).reshape(N, W).clone()
        pad[:, r] = False
        src = windows + self.positions
        if self.temporal_mode == "centre":
            h_temp = self.temporal_centre(src, pad)
        else:
            h_temp = self.temporal(src, src_key_padding_mask=pad)[:, r]
        # eq (4): [f_t; f_t - f_{t-1}; f_{t+1} - f_t], zero motion at episode edges.
        prev_out = inp["outside"][:, ctx - 1:ctx - 1 + L].reshape(N, 1)
        next_out = inp["outside"][:, ctx + 1:ctx + 1 + L].reshape(N, 1)
        prev = torch.where(prev_out, f_t, f_all[:, ctx - 1:ctx - 1 + L].reshape(N, F))
        nxt = torch.where(next_out, f_t, f_all[:, ctx + 1:ctx + 1 + L].reshape(N, F))
        h_motion = self.motion(torch.cat([f_t, f_t - prev, nxt - f_t], 1))
        h = self.fuse(torch.cat([h_temp, h_motion], 1))
        k_max = max(hd.num_phases for hd in self.heads)
        delta = f_t.new_zeros(N)
        phase_lp = f_t.new_full((N, k_max), -1e4)
        progress = f_t.new_zeros(N)
        for k, heads in enumerate(self.heads):                                        # eq (5), (7)
            idx = (inp["head"] == k).nonzero().squeeze(1)
            if idx.numel() == 0:
                continue
            hk = h.index_select(0, idx)
            log_z = heads.phase(hk).log_softmax(1)
            z = log_z.exp()
            if heads.num_phases < k_max:
                log_z = torch.cat([log_z, log_z.new_full((idx.numel(), k_max - heads.num_phases), -1e4)], 1)
            phase_lp = phase_lp.index_copy(0, idx, log_z)
            pk = torch.sigmoid(heads.progress(torch.cat([hk, heads.phase_embed(z)], 1))).squeeze(1)
            progress = progress.index_copy(0, idx, pk)
            g_in = torch.cat([out["logits"].index_select(0, idx), z, pk.unsqueeze(1)], 1)
            delta = delta.index_copy(0, idx, heads.correction(g_in).squeeze(1))
        out.update(delta=delta, phase_log_probs=phase_lp, progress=progress,
                   cost_hat=out["cost_raw"] + self.lam * delta)
        return out


def critic_parameters_reckoned(c, state_dim, tasks):
    F, ff = c["frame_dim"], c["temporal_ff"]
    n = encoder_parameters({"state": state_dim}, out_dim=F, vocab=c["vocab"])
    n += mlp_parameters(F, [c["base_hidden"]], c["num_bins"])
    n += (2 * c["window_radius"] + 1) * F                                             # positions
    per_layer = 3 * F * F + 3 * F + linear_parameters(F, F) + linear_parameters(F, ff) + linear_parameters(ff, F) + 4 * F
    n += c["temporal_layers"] * per_layer
    n += mlp_parameters(3 * F, [c["motion_dim"]], c["motion_dim"])
    n += mlp_parameters(F + c["motion_dim"], [c["hidden_dim"]], c["hidden_dim"])
    h, e = c["hidden_dim"], c["phase_embed_dim"]
    for k in tasks:
        n += linear_parameters(h, k) + k * e + linear_parameters(h + e, 1)
        n += mlp_parameters(c["num_bins"] + k + 1, [c["correction_hidden"]], 1)
    return n


def two_hot_targets(cost_norm, num_bins):
    x = cost_norm.float().clamp(0.0, 1.0) * (num_bins - 1)
    lower = x.floor().clamp_max(num_bins - 2).long()
    upper_w = x - lower.float()
    t = torch.zeros(x.size(0), num_bins)
    t.scatter_(1, lower.unsqueeze(1), (1.0 - upper_w).unsqueeze(1))
    t.scatter_(1, (lower + 1).unsqueeze(1), upper_w.unsqueeze(1))
    return t


def stage1_loss(out, b, c):
    """eq (8): CE vs two-hot + alpha_z phase NLL + alpha_p smooth-L1 progress, labels masked."""
    valid = b["valid"].nonzero().squeeze(1)
    target = two_hot_targets(b["cost_norm"].index_select(0, valid), c["num_bins"])
    log_p = out["logits"].index_select(0, valid).log_softmax(1)
    loss = -(target * log_p).sum(1).mean()
    known = (b["valid"] & (b["phase"] >= 0)).nonzero().squeeze(1)
    if known.numel() > 0:
        loss = loss + c["alpha_z"] * Fn.nll_loss(out["phase_log_probs"].index_select(0, known),
                                                 b["phase"].index_select(0, known))
    known = (b["valid"] & torch.isfinite(b["progress"])).nonzero().squeeze(1)
    if known.numel() > 0:
        loss = loss + c["alpha_p"] * Fn.smooth_l1_loss(out["progress"].index_select(0, known),
                                                       b["progress"].index_select(0, known))
    return loss


def stage2_loss(out, b):
    """eq (9): (C_hat - C)^2 over the real centres."""
    valid = b["valid"].nonzero().squeeze(1)
    return (out["cost_hat"].index_select(0, valid) - b["cost_norm"].index_select(0, valid)).pow(2).mean()


def progress_labels(phase, success):
    """targets/phase_progress: (i+1)/n within each phase segment; a failure's last segment unknown."""
    T = len(phase)
    out = [float("nan")] * T
    start = 0
    while start < T:
        end = start
        while end < T and phase[end] == phase[start]:
            end += 1
        last_incomplete = end == T and not success
        if phase[start] >= 0 and not last_incomplete:
            n = end - start
            for i in range(n):
                out[start + i] = (i + 1) / n
        start = end
    return out


def make_critic_episodes():
    """bench_critic.cpp's make_data: 16 episodes x 200 frames, 32-D normal state, 2 tasks, 4 phases."""
    g = torch.Generator().manual_seed(1)
    episodes = []
    for i in range(CRITIC_EPISODES):
        T = CRITIC_LENGTH
        phase = [4 * t // T for t in range(T)]
        success = i % 3 != 0
        episodes.append(dict(
            state=torch.randn(T, CRITIC_STATE_DIM, generator=g), task=i % 2,
            instruction="open the top drawer" if i % 2 else "put the bowl on the plate",
            success=success, step_limit=300, phase=torch.tensor(phase, dtype=torch.long),
            progress=torch.tensor(progress_labels(phase, success), dtype=torch.float32)))
    return episodes


class CriticFrames:
    """critic_frames.*: every frame of the episodes in concatenated tensors; a batch of chunks
    is a few index_selects with clamped indices and an `outside` mask."""

    def __init__(self, episodes, c):
        self.lengths_list = [e["state"].size(0) for e in episodes]
        self.lengths = torch.tensor(self.lengths_list)
        self.offsets = torch.cumsum(self.lengths, 0) - self.lengths
        self.total = int(self.lengths.sum())
        self.state = torch.cat([e["state"] for e in episodes])
        self.words_table = torch.tensor([instruction_word_ids(e["instruction"], c["vocab"], c["max_words"])
                                         for e in episodes])
        self.words_of_frame = torch.repeat_interleave(torch.arange(len(episodes)), self.lengths)
        # eq (2) targets with gamma 1: remaining steps + C_fail (the step limit) on failure,
        # normalised by the task's largest target (a failure of step_limit frames).
        costs = []
        for e, T in zip(episodes, self.lengths_list):
            c_fail = float(e["step_limit"])
            y = torch.arange(T, 0, -1, dtype=torch.float64) + (0.0 if e["success"] else c_fail)
            costs.append((y / (e["step_limit"] + c_fail)).float())
        self.cost_norm = torch.cat(costs)
        self.phase = torch.cat([e["phase"] for e in episodes])
        self.progress = torch.cat([e["progress"] for e in episodes])
        self.head = torch.repeat_interleave(torch.tensor([e["task"] for e in episodes]), self.lengths)
        self.max_cost_by_head = torch.tensor([600.0, 600.0])

    def chunks_of(self, e, L, shift=0):
        return [(e, s) for s in range(-shift, self.lengths_list[e], L)]

    def batch(self, chunks, L, ctx):
        ep = torch.tensor([c[0] for c in chunks])
        start = torch.tensor([c[1] for c in chunks])
        length = self.lengths.index_select(0, ep).unsqueeze(1)
        off = self.offsets.index_select(0, ep).unsqueeze(1)
        pos = start.unsqueeze(1) + torch.arange(-ctx, L + ctx).unsqueeze(0)
        outside = (pos < 0) | (pos >= length)
        clamped = torch.minimum(pos.clamp_min(0), length - 1)
        glob = (off + clamped).reshape(-1)
        centre = (off + clamped)[:, ctx:ctx + L].reshape(-1)
        return dict(
            input=dict(obs={"state": self.state.index_select(0, glob)},
                       words=self.words_table.index_select(0, self.words_of_frame.index_select(0, glob)),
                       outside=outside, head=self.head.index_select(0, centre), chunks=len(chunks),
                       chunk_len=L, context=ctx),
            valid=(~outside[:, ctx:ctx + L]).reshape(-1), frame=centre,
            cost_norm=self.cost_norm.index_select(0, centre), phase=self.phase.index_select(0, centre),
            progress=self.progress.index_select(0, centre))


def epoch_batches(frames, c, rng):
    """CriticTrainer::epoch_batches: a random shift per episode, shuffled chunks, 8 per batch."""
    L = c["chunk_len"]
    chunks = []
    for e in range(len(frames.lengths_list)):
        chunks += frames.chunks_of(e, L, rng.randint(0, L - 1))
    rng.shuffle(chunks)
    n = c["chunks_per_batch"]
    return [chunks[i:i + n] for i in range(0, len(chunks), n)]


def check_finite(v, what):
    if not math.isfinite(v):
        raise RuntimeError(f"non-finite loss in {what}")


def critic_train_bench(stage, args):
    """BM_CriticTrainStage1 / 2: set-up outside the clock; each call is one batch + one step."""
    c = CRITIC
    episodes = make_critic_episodes()
    frames = CriticFrames(episodes, c)
    torch.manual_seed(0)
    model = GlcCritic(c, CRITIC_STATE_DIM, CRITIC_TASKS, args.critic_temporal)
    ctx = c["window_radius"]
    batches = epoch_batches(frames, c, random.Random(2))
    if stage == 1:
        params = model.stage1_parameters()
        opt = torch.optim.AdamW(params, lr=c["lr"], weight_decay=c["weight_decay"], foreach=args.foreach or None)
    else:
        for p in model.stage1_parameters():
            p.requires_grad_(False)
        params = model.correction_parameters()
        opt = torch.optim.AdamW(params, lr=c["stage2_lr"], weight_decay=c["weight_decay"],
                                foreach=args.foreach or None)
    state = {"next": 0}

    def call():
        b = frames.batch(batches[state["next"]], c["chunk_len"], ctx)
        state["next"] = (state["next"] + 1) % len(batches)
        if stage == 1:
            model.train()
        else:
            model.eval()  # frozen parts in eval mode, as the C++ stage 2
        opt.zero_grad()
        out = model(b["input"])
        loss = stage1_loss(out, b, c) if stage == 1 else stage2_loss(out, b)
        loss.backward()
        nn.utils.clip_grad_norm_(params, c["grad_clip"])
        opt.step()
        check_finite(loss.item(), f"critic stage {stage}")
        return int(b["valid"].sum())

    return call


def critic_predict(model, episodes, c, centres_per_pass):
    """Critic::predict: frame tables, passes of eval_batch_frames centres, per-frame results
    scattered back, per-episode lists in return units."""
    with torch.no_grad():
        model.eval()
        frames = CriticFrames(episodes, c)
        L = c["eval_chunk_len"]
        per_pass = max(1, centres_per_pass // L)
        chunks = [ch for e in range(len(episodes)) for ch in frames.chunks_of(e, L, 0)]
        n = frames.total
        cost_raw, cost_hat = torch.zeros(n), torch.zeros(n)
        phase, progress = torch.full((n,), -1, dtype=torch.long), torch.full((n,), float("nan"))
        for i in range(0, len(chunks), per_pass):
            b = frames.batch(chunks[i:i + per_pass], L, c["window_radius"])
            out = model(b["input"])
            valid = b["valid"].nonzero().squeeze(1)
            where = b["frame"].index_select(0, valid)
            cost_raw.index_copy_(0, where, out["cost_raw"].index_select(0, valid))
            cost_hat.index_copy_(0, where, out["cost_hat"].index_select(0, valid))
            phase.index_copy_(0, where, out["phase_log_probs"].index_select(0, valid).argmax(1))
            progress.index_copy_(0, where, out["progress"].index_select(0, valid))
        scale = frames.max_cost_by_head.index_select(0, frames.head)
        result = []
        for e, (o, T) in enumerate(zip(frames.offsets.tolist(), frames.lengths_list)):
            s = slice(o, o + T)
            result.append(dict(cost_raw=(cost_raw[s] * scale[s]).tolist(), cost_hat=(cost_hat[s] * scale[s]).tolist(),
                               cost_raw_norm=cost_raw[s].tolist(), cost_hat_norm=cost_hat[s].tolist(),
                               phase_pred=phase[s].tolist(), progress_pred=progress[s].tolist()))
        return result


def critic_label_bench(centres, args):
    """BM_CriticLabel: each call labels all 16 episodes (3200 frames). The C++ first trains the
    critic for one epoch per stage; trained weights do not change the work, so this uses the
    initial ones."""
    c = CRITIC
    episodes = make_critic_episodes()
    torch.manual_seed(0)
    model = GlcCritic(c, CRITIC_STATE_DIM, CRITIC_TASKS, args.critic_temporal)
    model.encoder.fit_normalization({"state": torch.cat([e["state"] for e in episodes])})

    def call():
        critic_predict(model, episodes, c, centres)
        return CRITIC_EPISODES * CRITIC_LENGTH

    return call


# ---------------------------------------------------------------------------------------
# Flow-matching policy (src/policy/, policy_config.h defaults)

POLICY = dict(obs_dim=64, chunk_len=10, action_dim=7, time_embed_dim=32, condition_embed_dim=16, hidden=[256, 256],
              flow_steps=10, drop_prob=0.3, facd_w=1.0, batch_size=256, lr=1e-3, lr_min_ratio=0.1,
              weight_decay=1e-4, grad_clip=1.0, vocab=1024, max_words=16, eta=1.0, eta_plus=1.0, eta_minus=0.5)
POLICY_KEYS = {"state": 5, "proprio": 4}  # tests/support/synthetic_episode.h
POLICY_EXPECTED_PARAMETERS = 165510       # reckoned from the C++ config sizes (policy_parameters_reckoned)
TIME_SCALE, TIME_MAX_PERIOD = 1000.0, 10000.0


class FlowPolicy(nn.Module):
    """v_theta(a^tau, tau | o, g): [f(o); emb(tau); emb(g); a^tau] -> MLP -> velocity [H, A]."""

    def __init__(self, p, key_dims):
        super().__init__()
        self.p = p
        self.encoder = ObservationEncoder(key_dims, out_dim=p["obs_dim"], vocab=p["vocab"])
        self.condition_embedding = nn.Embedding(3, p["condition_embed_dim"])
        chunk = p["chunk_len"] * p["action_dim"]
        self.head = mlp(p["obs_dim"] + p["time_embed_dim"] + p["condition_embed_dim"] + chunk, p["hidden"], chunk)
        self.register_buffer("action_mean", torch.zeros(p["action_dim"]))
        self.register_buffer("action_std", torch.ones(p["action_dim"]))

    @torch.no_grad()
    def fit_action_normalization(self, actions):
        a = actions.double()
        mean = a.mean(0)
        std = (a - mean).pow(2).mean(0).sqrt().clamp_min(1e-3)
        self.action_mean.copy_(mean.float())
        self.action_std.copy_(std.float())

    def velocity(self, features, a_tau, tau, condition):
        n = a_tau.size(0)
        t_emb = sinusoidal_embedding(tau.reshape(-1) * TIME_SCALE, self.p["time_embed_dim"], TIME_MAX_PERIOD)
        g_emb = self.condition_embedding(condition.reshape(-1))
        x = torch.cat([features, t_emb, g_emb, a_tau.reshape(n, -1)], 1)
        return self.head(x).reshape(n, self.p["chunk_len"], self.p["action_dim"])

    def guided_velocity(self, features, a_tau, tau, kind):
        """eq (15) / (17): the branches stacked along the batch, one pass of the whole network."""
        n = a_tau.size(0)
        branches = {"none": [0], "prcfg": [0, 1], "facd": [0, 1, 2]}[kind]
        b = len(branches)
        if b == 1:
            return self.velocity(features, a_tau, tau, torch.zeros(n, dtype=torch.long))
        cond = torch.tensor(branches).repeat_interleave(n)
        v = self.velocity(features.repeat(b, 1), a_tau.repeat(b, 1, 1), tau.reshape(-1).repeat(b), cond)
        v_unc, v_pos = v[:n], v[n:2 * n]
        if kind == "prcfg":
            return v_unc + self.p["eta"] * (v_pos - v_unc)
        v_neg = v[2 * n:]
        return v_unc + self.p["eta_plus"] * (v_pos - v_unc) - self.p["eta_minus"] * (v_neg - v_unc)

    @torch.no_grad()
    def act(self, obs, words, kind, steps, generator):
        features = self.encoder(obs, words)
        n = features.size(0)
        a = torch.randn(n, self.p["chunk_len"], self.p["action_dim"], generator=generator)
        dt = 1.0 / steps
        for k in range(steps):  # eq (11): noise at tau = 0, data at tau = 1
            tau = torch.full((n,), k * dt)
            a = a + dt * self.guided_velocity(features, a, tau, kind)
        return a * self.action_std + self.action_mean


def policy_parameters_reckoned(p, key_dims):
    chunk = p["chunk_len"] * p["action_dim"]
    return (encoder_parameters(key_dims, out_dim=p["obs_dim"], vocab=p["vocab"]) + 3 * p["condition_embed_dim"] +
            mlp_parameters(p["obs_dim"] + p["time_embed_dim"] + p["condition_embed_dim"] + chunk, p["hidden"], chunk))


def make_policy_episodes():
    """bench_policy.cpp: 8 synthetic episodes of 120 frames (make_episode), labels' condition t % 3."""
    episodes = []
    for seed in range(8):
        T = 120
        t = torch.arange(T, dtype=torch.float64).unsqueeze(1)
        j = torch.arange(7, dtype=torch.float64).unsqueeze(0)
        episodes.append(dict(
            actions=torch.sin(0.1 * t + j + seed).float(),
            state=(t * 0.01 + torch.arange(5, dtype=torch.float64) + seed).float(),
            proprio=(-t * 0.02 + torch.arange(4, dtype=torch.float64)).float(),
            instruction="put the red block in the basket", task=0, demo=True,
            condition=[i % 3 for i in range(T)]))
    return episodes


class PolicyChunks:
    """policy_chunks.*: a chunk starting at every frame, padded past the end by the last action."""

    def __init__(self, episodes, p, with_conditions=True):
        self.H = p["chunk_len"]
        lengths = torch.tensor([e["actions"].size(0) for e in episodes])
        offsets = torch.cumsum(lengths, 0) - lengths
        self.obs = {k: torch.cat([e[k] for e in episodes]) for k in POLICY_KEYS}
        self.actions = torch.cat([e["actions"] for e in episodes])
        self.last_frame = torch.repeat_interleave(offsets + lengths - 1, lengths)
        self.episode_of_frame = torch.repeat_interleave(torch.arange(len(episodes)), lengths)
        tasks = sorted({e["task"] for e in episodes})
        self.task = torch.repeat_interleave(torch.tensor([tasks.index(e["task"]) for e in episodes]), lengths)
        self.demo = torch.repeat_interleave(torch.tensor([e["demo"] for e in episodes]), lengths)
        self.condition = (torch.tensor([c for e in episodes for c in e["condition"]]) if with_conditions
                          else torch.zeros(int(lengths.sum()), dtype=torch.long))
        self.words = torch.tensor([instruction_word_ids(e["instruction"], p["vocab"], p["max_words"])
                                   for e in episodes])

    def observations(self, frames):
        return ({k: t.index_select(0, frames) for k, t in self.obs.items()},
                self.words.index_select(0, self.episode_of_frame.index_select(0, frames)))

    def batch(self, frames):
        obs, words = self.observations(frames)
        steps = frames.unsqueeze(1) + torch.arange(self.H).unsqueeze(0)
        last = self.last_frame.index_select(0, frames).unsqueeze(1)
        index = torch.minimum(steps, last).reshape(-1)
        return dict(obs=obs, words=words, mask=(steps <= last).float(),
                    actions=self.actions.index_select(0, index).reshape(frames.size(0), self.H, -1),
                    condition=self.condition.index_select(0, frames))


def facd_loss(model, b, p, generator):
    """eq (16): every chunk's unconditional term plus, where the dropped condition is not none,
    a conditional term; all terms in one velocity pass."""
    n = b["condition"].size(0)
    keep = torch.rand(n, generator=generator) >= p["drop_prob"]
    dropped = torch.where(keep, b["condition"], torch.zeros_like(b["condition"]))
    cond_rows = (dropped != 0).nonzero().reshape(-1)
    rows = torch.cat([torch.arange(n), cond_rows])
    cond = torch.cat([torch.zeros(n, dtype=torch.long), dropped.index_select(0, cond_rows)])
    weight = torch.cat([torch.full((n,), 1.0 / n), torch.full((cond_rows.numel(),), p["facd_w"] / n)])
    features = model.encoder(b["obs"], b["words"]).index_select(0, rows)
    actions = b["actions"].index_select(0, rows)
    mask = b["mask"].index_select(0, rows)
    eps = torch.randn(actions.shape, generator=generator)
    tau = torch.rand(rows.numel(), generator=generator)
    t = tau.reshape(-1, 1, 1)
    a_tau = (1.0 - t) * eps + t * actions                                            # eq (11)
    v = model.velocity(features, a_tau, tau, cond)
    sq = (v - (actions - eps)).pow(2).mean(2)                                        # eq (12)
    terms = (sq * mask).sum(1) / mask.sum(1).clamp_min(1.0)
    return (terms * weight).sum()


def cosine_lr_factor(step, total, min_ratio):
    """nn::scheduled_lr (cosine, no warm-up) over base lr, for 1-based `step`."""
    if total <= 1:
        return 1.0
    t = (min(step, total) - 1) / (total - 1)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * t))


def train_policy(episodes, p, steps, foreach=False):
    """Policy::train with the FACD objective: chunk tables, model, normalisation, AdamW with a
    cosine rate, `steps` steps of batch 256 with gradient clipping."""
    chunks = PolicyChunks(episodes, p)
    torch.manual_seed(0)
    model = FlowPolicy(p, POLICY_KEYS)
    model.fit_action_normalization(chunks.actions)
    model.encoder.fit_normalization(chunks.obs)
    params = [q for q in model.parameters() if q.requires_grad]
    opt = torch.optim.AdamW(params, lr=p["lr"], weight_decay=p["weight_decay"], foreach=foreach or None)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: cosine_lr_factor(i + 1, steps, p["lr_min_ratio"]))
    generator = torch.Generator().manual_seed(0)
    order_gen = torch.Generator().manual_seed(1)
    total = chunks.actions.size(0)
    per_batch = min(total, p["batch_size"])
    order, cursor = None, total
    model.train()
    for _ in range(steps):
        if cursor + per_batch > total:  # epochs over seeded permutations of every frame
            order, cursor = torch.randperm(total, generator=order_gen), 0
        frames = order[cursor:cursor + per_batch]
        cursor += per_batch
        b = chunks.batch(frames)
        b["actions"] = (b["actions"] - model.action_mean) / model.action_std
        opt.zero_grad()
        loss = facd_loss(model, b, p, generator)
        loss.backward()
        nn.utils.clip_grad_norm_(params, p["grad_clip"])
        opt.step()
        sched.step()
        check_finite(loss.item(), "policy training")
    model.eval()
    return model


def policy_train_bench(steps, args):
    """BM_TrainStep: each call is one whole training run of `steps` steps (set-up included)."""
    episodes = make_policy_episodes()

    def call():
        train_policy(episodes, POLICY, steps, args.foreach)
        return steps * POLICY["batch_size"]

    return call


def policy_sample_bench(kind, args):
    """BM_Sample: each call is Policy::act on frames 0..15 of episode 0 (its chunk tables, a
    seeded generator, K = 10 Euler steps, actions back as lists)."""
    episodes = make_policy_episodes()
    model = train_policy(episodes, POLICY, 5, args.foreach)
    state = {"seed": 0}
    frames = torch.arange(16)

    def call():
        chunks = PolicyChunks([episodes[0]], POLICY, with_conditions=False)
        g = torch.Generator().manual_seed(state["seed"])
        state["seed"] += 1
        obs, words = chunks.observations(frames)
        actions = model.act(obs, words, kind, POLICY["flow_steps"], g)
        actions.reshape(16, -1).tolist()
        return 1

    return call


# ---------------------------------------------------------------------------------------
# Harness


def benchmarks(args):
    """(name, unit, threads, factory) in the C++ order, with the C++ argument lists."""
    out = []
    for t in args.thread_list:
        out.append((f"BM_CriticTrainStage1/{t}", "frames/s", t, lambda a: critic_train_bench(1, a)))
    for t in args.thread_list:
        out.append((f"BM_CriticTrainStage2/{t}", "frames/s", t, lambda a: critic_train_bench(2, a)))
    for t, centres in [(1, 512), (2, 512), (1, 128), (1, 2048), (2, 2048)]:
        if t in args.thread_list:
            out.append((f"BM_CriticLabel/{t}/{centres}", "frames/s", t,
                        lambda a, centres=centres: critic_label_bench(centres, a)))
    for steps in (20, 100):
        if args.quick and steps == 100:
            continue
        for t in args.thread_list:
            out.append((f"BM_TrainStep/{t}/{steps}", "chunks/s", t, lambda a, s=steps: policy_train_bench(s, a)))
    for i, kind in enumerate(["none", "prcfg", "facd"]):  # the order of pace::GuidanceKind; 1 thread as the C++
        out.append((f"BM_Sample/{i}", "ms", 1, lambda a, k=kind: policy_sample_bench(k, a)))
    if args.only:
        out = [b for b in out if re.search(args.only, b[0])]
    return out


def measure(call, unit, args):
    for _ in range(args.warmup):
        call()
    runs = []
    for _ in range(args.repeats):
        items, calls = 0, 0
        t0 = time.perf_counter()
        while True:
            items += call()
            calls += 1
            elapsed = time.perf_counter() - t0
            if elapsed >= args.min_time:
                break
        runs.append(elapsed / calls * 1e3 if unit == "ms" else items / elapsed)
    return runs


def loaded_blas():
    try:
        with open("/proc/self/maps") as f:
            libs = {line.split()[-1] for line in f if "blas" in line.split()[-1]}
        return sorted(libs)
    except OSError:
        return []


def check_parameter_counts():
    critic = GlcCritic(CRITIC, CRITIC_STATE_DIM, CRITIC_TASKS)
    policy = FlowPolicy(POLICY, POLICY_KEYS)
    rows = [("critic", count(critic), critic_parameters_reckoned(CRITIC, CRITIC_STATE_DIM, CRITIC_TASKS),
             CRITIC_EXPECTED_PARAMETERS),
            ("policy", count(policy), policy_parameters_reckoned(POLICY, POLICY_KEYS), POLICY_EXPECTED_PARAMETERS)]
    for name, got, reckoned, expected in rows:
        print(f"parameters: {name}: {got} (modules), {reckoned} (reckoned from the C++ sizes), {expected} (expected)")
        assert got == reckoned == expected, f"{name} parameter count {got} != {expected}"
    g2 = sum(p.numel() for p in critic.correction_parameters())
    print(f"parameters: critic stage 2 trains G_psi of both tasks: {g2}")
    return {name: got for name, got, _, _ in rows}


def main():
    args = ARGS
    if args.list:
        for name, unit, threads, _ in benchmarks(args):
            print(f"{name}\t{unit}\t{threads} thread(s)")
        return 0
    print(f"torch {torch.__version__}, Python {platform.python_version()}, BLAS {', '.join(loaded_blas()) or '?'}")
    print(f"repeats {args.repeats}, min time {args.min_time} s, warm-up {args.warmup}, critic temporal "
          f"'{args.critic_temporal}', AdamW foreach {bool(args.foreach)}")
    params = check_parameter_counts()
    results = {}
    print(f"\n{'benchmark':<28} {'unit':>9} {'median':>12} {'min':>12} {'max':>12}")
    for name, unit, threads, factory in benchmarks(args):
        torch.set_num_threads(threads)
        call = factory(args)
        runs = measure(call, unit, args)
        med = statistics.median(runs)
        results[name] = dict(median=med, unit=unit, threads=threads, runs=runs)
        print(f"{name:<28} {unit:>9} {med:12.2f} {min(runs):12.2f} {max(runs):12.2f}", flush=True)
    if args.json:
        meta = dict(torch=torch.__version__, python=platform.python_version(), blas=loaded_blas(),
                    repeats=args.repeats, min_time=args.min_time, warmup=args.warmup, quick=args.quick,
                    critic_temporal=args.critic_temporal, foreach=bool(args.foreach), parameters=params)
        with open(args.json, "w") as f:
            json.dump(dict(meta=meta, results=results), f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
