"""Probe: does clothflat's cloth run under mujoco-warp, and how close is it to CPU MuJoCo?

Steps the same model from the same state in CPU MuJoCo and in mujoco-warp (Warp's CPU device, or a GPU
where there is one) and prints, at checkpoints, the largest and mean distance between the two engines'
cloth vertices in mm, and seconds per step of each. Experiment `drop`: the flat cloth lifted 5 cm falls
and settles (200 steps). Experiment `grasp`: the corner vertex `cloth_0` is grasped by the mocap picker
through the `grasp` connect equality, lifted 5 cm (100 steps), carried 10 cm (100 steps), released
(100 steps).

mujoco-warp is not a clothflat dependency: run this in its own environment (`pip install mujoco==4.0.1
mujoco-warp`), on an XML written by clothflat's environment:

    python -c "from clothflat.env.cloth import build_xml; from clothflat.env.config import ClothConfig; \\
        print(build_xml(ClothConfig()))" > cloth.xml
    python benchmarks/probe_mujoco_warp.py cloth.xml grasp [--device cpu] [--solver newton]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np
import warp as wp

import mujoco_warp as mjw

LIFT, CARRY, STEPS_PER_LEG = 0.05, 0.10, 100


def picker_schedule(start: np.ndarray, k: int) -> tuple[np.ndarray, int]:
    """The grasp experiment's picker position and grasp switch at step k (1-based)."""
    p = start.copy()
    p[2] += LIFT * min(k, STEPS_PER_LEG) / STEPS_PER_LEG
    p[0] += CARRY * min(max(k - STEPS_PER_LEG, 0), STEPS_PER_LEG) / STEPS_PER_LEG
    return p, int(k <= 2 * STEPS_PER_LEG)


def initial_state(mjm: mujoco.MjModel, experiment: str):
    """The model (edited for the grasp) and the starting data, plus the step count and checkpoints."""
    cloth = np.array(mjm.flex_vertbodyid)
    mjd = mujoco.MjData(mjm)
    if experiment == "drop":
        z_joints = [j for j in range(mjm.njnt) if mjm.jnt_bodyid[j] in set(cloth) and np.allclose(mjm.jnt_axis[j], [0, 0, 1])]
        mjd.qpos[mjm.jnt_qposadr[z_joints]] += LIFT
        mujoco.mj_forward(mjm, mjd)
        return mjd, 200, [10, 50, 200], None
    grasp = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_EQUALITY, "grasp")
    corner = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_BODY, "cloth_0")
    mjm.eq_obj1id[grasp] = corner  # before put_model: mujoco-warp shares eq_obj1id across worlds
    mjm.eq_data[grasp, :6] = 0.0
    mujoco.mj_forward(mjm, mjd)
    start = mjd.xpos[corner].copy()
    mjd.mocap_pos[mjm.body_mocapid[mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_BODY, "gripper")]] = start
    mjd.eq_active[grasp] = 1
    mujoco.mj_forward(mjm, mjd)
    return mjd, 3 * STEPS_PER_LEG, [10, 100, 200, 210, 250, 300], (start, grasp)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("xml")
    parser.add_argument("experiment", choices=("drop", "grasp"))
    parser.add_argument("--device", default="cpu", help="Warp device: cpu or cuda:0")
    parser.add_argument("--solver", choices=("model", "newton"), default="model")
    args = parser.parse_args()
    mjm = mujoco.MjModel.from_xml_path(args.xml)
    if args.solver == "newton":
        mjm.opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    mjd, steps, checks, grasp = initial_state(mjm, args.experiment)
    cloth = np.array(mjm.flex_vertbodyid)

    cpu = mujoco.MjData(mjm)
    cpu.qpos[:], cpu.qvel[:], cpu.mocap_pos[:], cpu.eq_active[:] = mjd.qpos, mjd.qvel, mjd.mocap_pos, mjd.eq_active
    mujoco.mj_forward(mjm, cpu)
    wp.set_device(args.device)
    m = mjw.put_model(mjm)
    d = mjw.put_data(mjm, mjd, nconmax=600, njmax=2048)
    positions = {"cpu": {}, "warp": {}}
    seconds = {"cpu": [], "warp": []}
    for k in range(1, steps + 1):
        if grasp is not None:
            target, active = picker_schedule(grasp[0], k)
            cpu.mocap_pos[0], cpu.eq_active[grasp[1]] = target, active
            d.mocap_pos.assign(target.astype(np.float32).reshape(1, 1, 3))
            d.eq_active.assign(cpu.eq_active.astype(bool).reshape(1, -1))
        t0 = time.perf_counter()
        mujoco.mj_step(mjm, cpu)
        seconds["cpu"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        mjw.step(m, d)
        wp.synchronize()
        seconds["warp"].append(time.perf_counter() - t0)  # step 1 includes compiling the kernels
        if k in checks:
            positions["cpu"][k] = cpu.xpos[cloth].copy()
            positions["warp"][k] = d.xpos.numpy()[0, cloth].astype(np.float64)
    print(f"{args.experiment} on {args.xml}: mujoco {mujoco.__version__}, mujoco-warp {mjw.__version__}, "
          f"warp {wp.__version__} on {args.device}; first warp step {seconds['warp'][0]:.1f} s (kernel compile)")
    print("| step | max dx (mm) | mean dx (mm) |\n|---|---|---|")
    for k in checks:
        dx = np.linalg.norm(positions["cpu"][k] - positions["warp"][k], axis=1) * 1000
        print(f"| {k} | {dx.max():.4f} | {dx.mean():.4f} |")
    print(f"s/step: CPU MuJoCo {np.median(seconds['cpu']):.5f}, mujoco-warp {np.median(seconds['warp'][1:]):.5f}")


if __name__ == "__main__":
    main()
