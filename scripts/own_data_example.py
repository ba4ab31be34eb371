#!/usr/bin/env python3
"""Write a small example of "your own robot data" in LIBERO's layout (docs/own-data.md).

    python3 scripts/own_data_example.py [FOLDER] [--image-size N]

writes into FOLDER (default: the current folder)

  bowl_on_plate_demo.hdf5            6 demonstrations, LIBERO's scripts/create_dataset.py layout
  bowl_on_plate_rollouts_round1.hdf5 8 rollouts of a policy (4 succeed, 4 fail), the same layout
                                     and, like most evaluation scripts' files, no outcome inside
  boundaries.csv                     the phase boundaries (reach, grasp, place) of all 14, by the
                                     source's FILE:DEMO names, as a person marks them

The task: a gripper reaches a bowl, grasps it and carries it to a plate. A failed rollout
either closes on nothing (the bowl slipped away: the fingers close fully) and wanders until the
step limit (90), or drops the bowl on the way and wanders. Observations: obs/ee_states [T,6],
obs/gripper_states [T,2], obs/joint_states [T,7], obs/agentview_rgb and obs/eye_in_hand_rgb
[T,N,N,3] uint8; actions [T,7]; the simulator's states [T,9]. Deterministic (seeded).

Needs Python 3 with numpy and h5py (Debian: python3-h5py).
"""
import os
import sys

import h5py
import numpy as np

INSTRUCTION = "put the black bowl on the plate"
TASK_STEM = "KITCHEN_SCENE1_put_the_black_bowl_on_the_plate"
STEP_LIMIT = 90
START = np.array([0.0, 0.0, 0.3])
BOWL = np.array([0.3, 0.1, 0.05])
PLATE = np.array([0.05, -0.3, 0.08])
OPEN, HOLDING, CLOSED = 0.04, 0.02, 0.0
# Rollout outcomes of the example (True: success). docs/own-data.md's outcomes.csv lists them.
ROLLOUT_SUCCESS = [True, False, True, True, False, True, False, False]


def lerp(a, b, n):
    """n points on the segment from a to b, the last of them b."""
    s = (np.arange(1, n + 1) / n)[:, None]
    return a[None, :] + s * (b - a)[None, :]


def episode(rng, noise, failure=None):
    """Per-frame ee position, gripper width, bowl position, phase first frames, final progress."""
    n_reach = int(rng.integers(18, 24))
    n_grasp = int(rng.integers(8, 12))
    n_place = int(rng.integers(22, 28))
    jitter = lambda n: rng.normal(0.0, noise, size=(n, 3))
    reach = lerp(START, BOWL + np.array([0, 0, 0.02]), n_reach) + jitter(n_reach)
    grasp_pos = np.repeat(reach[-1:], n_grasp, axis=0) + jitter(n_grasp) * 0.3
    firsts = [0, n_reach]
    final_progress = None
    if failure == "miss":
        # The fingers close fully: the bowl was not under them. Then it wanders.
        width = np.concatenate([np.full(n_reach, OPEN), np.linspace(OPEN, CLOSED, n_grasp)])
        pos = np.concatenate([reach, grasp_pos])
        bowl = np.repeat((BOWL + np.array([0.04, 0.0, 0.0]))[None], n_reach + n_grasp, axis=0)
        rest = STEP_LIMIT - len(pos)
        wander = pos[-1] + np.cumsum(rng.normal(0, 0.01, size=(rest, 3)), axis=0)
        pos = np.concatenate([pos, wander])
        width = np.concatenate([width, np.full(rest, CLOSED)])
        bowl = np.concatenate([bowl, np.repeat(bowl[-1:], rest, axis=0)])
        final_progress = 0.5
    else:
        place = lerp(grasp_pos[-1], PLATE + np.array([0, 0, 0.04]), n_place) + jitter(n_place)
        width = np.concatenate([np.full(n_reach, OPEN), np.linspace(OPEN, HOLDING, n_grasp), np.full(n_place, HOLDING)])
        pos = np.concatenate([reach, grasp_pos, place])
        bowl = np.concatenate([np.repeat(BOWL[None], n_reach + n_grasp, axis=0), place - np.array([0, 0, 0.02])])
        firsts.append(n_reach + n_grasp)
        if failure == "drop":
            # The bowl falls a third of the way to the plate; the gripper closes and wanders.
            k = n_reach + n_grasp + n_place // 3
            rest = STEP_LIMIT - k
            wander = pos[k - 1] + np.cumsum(rng.normal(0, 0.01, size=(rest, 3)), axis=0)
            pos = np.concatenate([pos[:k], wander])
            width = np.concatenate([width[:k], np.full(rest, CLOSED)])
            fallen = bowl[k - 1] * np.array([1, 1, 0]) + np.array([0, 0, 0.05])
            bowl = np.concatenate([bowl[:k], np.repeat(fallen[None], rest, axis=0)])
            final_progress = 0.3
        else:
            # Release: the fingers open over the plate.
            n_open = 4
            pos = np.concatenate([pos, np.repeat(pos[-1:], n_open, axis=0)])
            width = np.concatenate([width, np.linspace(HOLDING, OPEN, n_open)])
            bowl = np.concatenate([bowl, np.repeat(bowl[-1:], n_open, axis=0)])
    return pos, width, bowl, firsts, final_progress


def render(pos, bowl, size, eye):
    """A top view (agentview) or a view centred on the gripper (eye in hand), as uint8 RGB."""
    T = len(pos)
    img = np.full((T, size, size, 3), 40, dtype=np.uint8)
    scale = size / 1.0

    def to_px(p, centre):
        return (np.clip(((p[:, 0] - centre[:, 0]) + 0.5) * scale, 0, size - 1).astype(int),
                np.clip(((p[:, 1] - centre[:, 1]) + 0.5) * scale, 0, size - 1).astype(int))

    centre = pos if eye else np.zeros_like(pos)
    r = max(1, size // 16)
    for thing, colour in ((np.repeat(PLATE[None], T, axis=0), (60, 200, 60)), (bowl, (20, 20, 20)), (pos, (220, 40, 40))):
        xs, ys = to_px(thing, centre)
        for t in range(T):
            img[t, max(0, ys[t] - r):ys[t] + r + 1, max(0, xs[t] - r):xs[t] + r + 1] = colour
    return img


def write_file(path, episodes, size, record_rewards):
    tmp = path + ".tmp.%d" % os.getpid()
    with h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        data.attrs["problem_info"] = '{"problem_name": "libero_kitchen_tabletop_manipulation", ' \
                                     '"language_instruction": "%s"}' % INSTRUCTION
        data.attrs["env_args"] = '{"type": 1, "env_name": "Libero_Kitchen_Tabletop_Manipulation"}'
        data.attrs["bddl_file_name"] = "libero/bddl_files/libero_10/%s.bddl" % TASK_STEM
        data.attrs["num_demos"] = len(episodes)
        total = 0
        for i, (pos, width, bowl, _, _, success) in enumerate(episodes):
            T = len(pos)
            total += T
            demo = data.create_group("demo_%d" % i)
            demo.attrs["num_samples"] = T
            obs = demo.create_group("obs")
            quat = np.tile([1.0, 0.0, 0.0], (T, 1))
            obs["ee_states"] = np.concatenate([pos, quat], axis=1)
            obs["gripper_states"] = np.stack([width / 2, -width / 2], axis=1)
            obs["joint_states"] = np.sin(pos @ np.arange(21).reshape(3, 7) * 0.7 + np.arange(7))
            obs.create_dataset("agentview_rgb", data=render(pos, bowl, size, eye=False), compression="gzip")
            obs.create_dataset("eye_in_hand_rgb", data=render(pos, bowl, size, eye=True), compression="gzip")
            velocity = np.diff(np.concatenate([pos, pos[-1:]]), axis=0) * 10.0
            grip = np.where(np.diff(np.concatenate([width, width[-1:]])) < 0, 1.0, -1.0)
            grip[width <= HOLDING] = 1.0
            demo["actions"] = np.concatenate([velocity, np.zeros((T, 3)), grip[:, None]], axis=1)
            demo["states"] = np.concatenate([pos, bowl, np.zeros((T, 3))], axis=1)
            if record_rewards:
                rewards = np.zeros(T, dtype=np.uint8)
                dones = np.zeros(T, dtype=np.uint8)
                rewards[-1] = dones[-1] = 1
                demo["rewards"] = rewards
                demo["dones"] = dones
        data.attrs["total"] = total
    os.replace(tmp, path)


def main(argv):
    args = list(argv)
    size = 32
    if "--image-size" in args:
        k = args.index("--image-size")
        size = int(args[k + 1])
        del args[k:k + 2]
    if len(args) > 1 or (args and args[0].startswith("-")):
        sys.exit(__doc__)
    folder = args[0] if args else "."
    os.makedirs(folder, exist_ok=True)
    rng = np.random.default_rng(20261222)
    demos = [episode(rng, 0.004) + (True,) for _ in range(6)]
    failures = iter(["miss", "drop", "miss", "drop"])
    rollouts = [episode(rng, 0.012, None if ok else next(failures)) + (ok,) for ok in ROLLOUT_SUCCESS]
    demo_file = "%s_demo.hdf5" % "bowl_on_plate"
    rollout_file = "bowl_on_plate_rollouts_round1.hdf5"
    write_file(os.path.join(folder, demo_file), demos, size, record_rewards=True)
    write_file(os.path.join(folder, rollout_file), rollouts, size, record_rewards=False)
    lines = ["episode,phase,first_frame,final_progress"]
    for file_name, episodes in ((demo_file, demos), (rollout_file, rollouts)):
        for i, (_, _, _, firsts, final_progress, _) in enumerate(episodes):
            for k, first in enumerate(firsts):
                last = k == len(firsts) - 1
                fp = "%g" % final_progress if (last and final_progress is not None) else ""
                lines.append("%s:demo_%d,%d,%d,%s" % (file_name, i, k, first, fp))
    tmp = os.path.join(folder, "boundaries.csv.tmp.%d" % os.getpid())
    with open(tmp, "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(tmp, os.path.join(folder, "boundaries.csv"))
    frames = sum(len(e[0]) for e in demos + rollouts)
    print("wrote %s (6 demos), %s (8 rollouts), boundaries.csv in %s: %d frames" % (demo_file, rollout_file, folder, frames))


if __name__ == "__main__":
    main(sys.argv[1:])
