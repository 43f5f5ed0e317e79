"""What bounds each robot under the 1 m/s pushes: its stance against the kick (from the URDF) and its motors at the
falls (falls.csv). Run from the repository root:

    python docs/results/2026-12-24-push-row/push_bounds.py > docs/results/2026-12-24-push-row/push_bounds.md

The stance: forward kinematics of the default pose from the URDF (the package's merged articulation), the base at
its standing height. A planar kick dv moves the linear-inverted-pendulum capture point dv * sqrt(z_com / g) from the
centre of mass; where that lies beyond the feet, only a step can keep the robot up. The motors: over the last second
before each held-out fall under the pushes (three draws, both seeds), the largest |tau_j| over its effort limit
(torque_peak_ratio, 1 is saturation) and the joint-steps beyond a joint limit (limit_steps).
"""

import statistics
from pathlib import Path

import numpy as np

from crossloco.core.rotations import axis_rotation
from crossloco.evaluation.falls import PUSHED_S, push_side
from crossloco.robot.description import load_robot
from push_falls import push_falls  # this folder's reader of the push row's falls.csv

HERE = Path(__file__).resolve().parent
G = 9.81
RUNS = {"aliengo": ["augment_push15_s1", "augment_push15_s2"], "go2": ["go2_all_s1", "go2_all_s2"]}


def stance(name: str) -> dict:
    """Whole-body centre of mass and feet of the default pose, trunk level, feet on the ground (base frame axes)."""
    robot = load_robot(name)
    art = robot.articulation()
    legs = robot.leg_geometry(model=art)  # also checks that every leg joint turns about +x or +y
    q = dict(zip(robot.joints, robot.default_joint_pos))
    base_z = legs.standing_height(robot.default_joint_pos)
    world = {art.bodies[0].name: (np.eye(3), np.array([0.0, 0.0, base_z]))}
    for j in art.joints:  # topological order: the parent's pose is known
        R_p, p_p = world[j.parent]
        turn = axis_rotation(int(np.argmax(j.axis)), q.get(j.name, 0.0))
        world[j.child] = (R_p @ j.frame.R @ turn, p_p + R_p @ j.frame.p)
    mass = art.total_mass
    com = sum(b.mass * (world[b.name][1] + world[b.name][0] @ b.com) for b in art.bodies) / mass
    feet = legs.feet(robot.default_joint_pos) + np.array([0.0, 0.0, base_z])  # trunk frame, FR FL RR RL
    efforts = {kind: art.joint(robot.joints[i]).effort for i, kind in enumerate(("hip", "thigh", "calf"))}
    return {"mass": mass, "com": com, "feet": feet, "efforts": efforts}


def main() -> None:
    print("Stance of the default pose against a planar kick (the feet relative to the centre of mass, in the base's "
          "axes; the capture point's offset dv * sqrt(z_com / g)):\n")
    print("| robot | mass | z_com | front feet ahead | rear feet behind | feet to the side | capture offset, 1.0 m/s "
          "| 1.5 m/s | effort limits hip / thigh / calf | hip effort per kg |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in RUNS:
        s = stance(name)
        rel = s["feet"] - s["com"]
        zc = s["com"][2]
        e = s["efforts"]
        print(f"| {name} | {s['mass']:.1f} kg | {zc:.3f} m | {rel[:2, 0].mean():.3f} m | {-rel[2:, 0].mean():.3f} m "
              f"| {np.abs(rel[:, 1]).mean():.3f} m | {1.0 * np.sqrt(zc / G):.3f} m | {1.5 * np.sqrt(zc / G):.3f} m "
              f"| {e['hip']:.1f} / {e['thigh']:.1f} / {e['calf']:.1f} N m | {e['hip'] / s['mass']:.2f} N m/kg |")
    print(f"\nThe held-out falls under the pushes within {PUSHED_S:.0f} s of a kick (three draws, both seeds), their "
          "last second:\n")
    print("| robot | run | falls | sideways kicks | torque_peak_ratio, median | at an effort limit (ratio >= 0.99) "
          "| falls with a joint beyond its limit |")
    print("|---|---|---|---|---|---|---|")
    for name, runs in RUNS.items():
        for run in runs:
            falls = [r for r in push_falls(HERE / run, draws=3)
                     if r["since_push_s"] and float(r["since_push_s"]) <= PUSHED_S]
            ratios = [float(r["torque_peak_ratio"]) for r in falls]
            sideways = sum(push_side(float(r["push_heading_deg"])) in ("to the left", "to the right") for r in falls)
            print(f"| {name} | {run} | {len(falls)} | {sideways} | {statistics.median(ratios):.2f} "
                  f"| {sum(x >= 0.99 for x in ratios)} | {sum(int(r['limit_steps']) > 0 for r in falls)} |")


if __name__ == "__main__":
    main()
