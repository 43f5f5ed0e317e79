"""Actuator, gain, mass and scaling ratios of the Aliengo and the Go2 as this project simulates them.

Reads only the repository: crossloco/robot/descriptions/{aliengo,go2}.toml through crossloco.robot.description
(the URDFs under assets/urdf/, merged as the simulator gets them). Run from the repository root:
    python tools/analysis/why_aliengo/physics.py > docs/results/2026-12-25-why-aliengo/physics.txt
Static standing: trunk level, feet of the default pose on the ground, vertical ground forces only, split over the
four feet by the minimum-norm solution of force and moment balance about the whole-robot centre of mass; the
joint torque holds the distal links' weight and the foot's ground force. [CL] rows: CrossLoco's own Aliengo
(../shared/assets/aliengo/PARAMETERS.md sections 2, 3: 20.638 kg, efforts 44/44/55 N m), same geometry.
"""

import numpy as np

from crossloco.robot.description import load_robot

G = 9.81


def rot(axis, a):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def analyse(name):
    d = load_robot(name)
    art = d.articulation()
    geo = d.leg_geometry(model=art)
    q0 = np.asarray(d.default_joint_pos)
    M = art.total_mass
    trunk = art.body(d.trunk)
    # forward kinematics of every body at the default pose, trunk frame
    coms = [(trunk.mass, np.asarray(trunk.com, float))]
    legs = []
    for leg in range(4):
        R, p = np.eye(3), np.zeros(3)
        chain = []
        for k, jn in enumerate(d.joints[3 * leg: 3 * leg + 3]):
            j = art.joint(jn)
            p = R @ j.frame.p + p
            R = R @ j.frame.R
            axis_w = R @ j.axis
            R = R @ rot(j.axis, q0[3 * leg + k])
            b = art.body(j.child)
            com_w = R @ b.com + p
            chain.append(dict(joint=j, p=p.copy(), axis=axis_w, mass=b.mass, com=com_w))
            coms.append((b.mass, com_w))
            if k == 2:
                foot = R @ b.link_frames[d.feet[leg]].p + p
        legs.append((chain, foot))
    c = sum(m * x for m, x in coms) / M
    feet = np.array([f for _, f in legs])
    A = np.vstack([np.ones(4), feet[:, 0] - c[0], feet[:, 1] - c[1]])
    F = np.linalg.pinv(A) @ np.array([M * G, 0, 0])
    tau = np.zeros(12)
    for leg, (chain, foot) in enumerate(legs):
        for k in range(3):
            pj, ax = chain[k]["p"], chain[k]["axis"]
            t = np.cross(foot - pj, [0, 0, F[leg]])
            for kk in range(k, 3):
                t = t + np.cross(chain[kk]["com"] - pj, [0, 0, -chain[kk]["mass"] * G])
            tau[3 * leg + k] = -ax @ t
    eff = np.array([art.joint(n).effort for n in d.joints])
    vel = np.array([art.joint(n).velocity for n in d.joints])
    L = geo.thigh_length + geo.calf_length
    return dict(d=d, M=M, trunk=trunk.mass, geo=geo, L=L, F=F, tau=tau, eff=eff, vel=vel, com=c, feet=feet,
                kin_h=geo.standing_height(q0), base_h=d.standing_height())


def main():
    rows = {n: analyse(n) for n in ("aliengo", "go2")}
    a, g = rows["aliengo"], rows["go2"]
    cl_M, cl_eff = 20.638, np.array([44.0, 44.0, 55.0])
    print("# physics.py output (code: this folder's README names the commit)\n")
    for n, r in rows.items():
        d = r["d"]
        print(f"## {n}: total mass {r['M']:.3f} kg (trunk body {r['trunk']:.3f} kg incl. merged links), "
              f"thigh {r['geo'].thigh_length:.4f} m + calf {r['geo'].calf_length:.4f} m = leg {r['L']:.4f} m, "
              f"foot r {r['geo'].foot_radius:.4f} m")
        print(f"   kp {d.kp} kd {d.kd} action_scale {d.action_scale}; base_height (speed scale numerator) {r['base_h']:.3f} m, "
              f"kinematic height of default pose {r['kin_h']:.4f} m, min_base_height {d.min_base_height}")
        print(f"   effort hip/thigh/calf {r['eff'][:3].round(3).tolist()} N m, velocity {r['vel'][:3].round(2).tolist()} rad/s")
        print(f"   whole-robot COM at default pose (trunk frame) {r['com'].round(4).tolist()}; foot x {r['feet'][:, 0].round(4).tolist()}")
        print(f"   static ground force per foot FR,FL,RR,RL {r['F'].round(2).tolist()} N (m g / 4 = {r['M'] * G / 4:.2f})")
        print(f"   static torque FR leg hip/thigh/calf {r['tau'][:3].round(2).tolist()}, RR leg {r['tau'][6:9].round(2).tolist()} N m")
        print()

    def line(label, fa, fg, fmt="{:.3f}"):
        print(f"| {label} | " + " | ".join(fmt.format(v) for v in (fa, fg)) + f" | {fa / fg:.2f} |")

    print("| quantity | Aliengo | Go2 | Aliengo / Go2 |")
    print("|---|---|---|---|")
    line("mass M [kg]", a["M"], g["M"])
    line("leg length L = thigh + calf [m]", a["L"], g["L"])
    line("base height the human speed is scaled to, h [m]", a["base_h"], g["base_h"])
    line("h / L", a["base_h"] / a["L"], g["base_h"] / g["L"])
    for k, j in enumerate(("hip", "thigh", "calf")):
        line(f"{j} effort limit [N m]", a["eff"][k], g["eff"][k], "{:.2f}")
        line(f"{j} effort / M [N m/kg]", a["eff"][k] / a["M"], g["eff"][k] / g["M"])
        line(f"{j} effort / (M g L)", a["eff"][k] / (a["M"] * G * a["L"]), g["eff"][k] / (g["M"] * G * g["L"]))
    line("kp / (M g L) [1/rad]", a["d"].kp / (a["M"] * G * a["L"]), g["d"].kp / (g["M"] * G * g["L"]))
    line("kd / kp = PD time constant [s]", a["d"].kd / a["d"].kp, g["d"].kd / g["d"].kp)
    line("kp x action_scale = torque per unit action [N m]", a["d"].kp * a["d"].action_scale, g["d"].kp * g["d"].action_scale, "{:.2f}")
    for k, j in enumerate(("thigh", "calf")):
        kk = k + 1
        line(f"{j}: target error that saturates, effort / kp [rad]", a["eff"][kk] / a["d"].kp, g["eff"][kk] / g["d"].kp)
        line(f"{j}: damping torque at 10 rad/s, 10 kd / effort", 10 * a["d"].kd / a["eff"][kk], 10 * g["d"].kd / g["eff"][kk])
        line(f"{j}: joint speed limit [rad/s] (not enforced, see README)", a["vel"][kk], g["vel"][kk], "{:.2f}")
    for leg, idx in (("front", slice(0, 3)), ("rear", slice(6, 9))):
        ta, tg = np.abs(a["tau"][idx]), np.abs(g["tau"][idx])
        line(f"standing calf torque, {leg} leg [N m]", ta[2], tg[2], "{:.2f}")
        line(f"standing calf torque / limit, {leg}", ta[2] / a["eff"][2], tg[2] / g["eff"][2])
        line(f"standing thigh torque / limit, {leg}", ta[1] / a["eff"][1], tg[1] / g["eff"][1])
        line(f"PD sag at action 0, calf, {leg}: torque / kp [rad]", ta[2] / a["d"].kp, tg[2] / g["d"].kp)
        # a trot holds the body on two feet: each stance leg carries about twice its static share
        line(f"calf torque with the body on 2 feet / limit, {leg}", 2 * ta[2] / a["eff"][2], 2 * tg[2] / g["eff"][2])
        line(f"  same with effort x 0.8 (the low end of effort_scale)", 2 * ta[2] / (0.8 * a["eff"][2]), 2 * tg[2] / (0.8 * g["eff"][2]))
    line("speed per unit (stride frequency x joint amplitude) ~ L [m]", a["L"], g["L"])
    line("target speed per unit human speed ~ h / hip_h", a["base_h"], g["base_h"])
    line("joint amplitude x frequency the targets ask ~ h / L", a["base_h"] / a["L"], g["base_h"] / g["L"])
    line("Froude number at the target, ~ h^2 / L", a["base_h"] ** 2 / a["L"], g["base_h"] ** 2 / g["L"])
    line("payload +3 kg (training's top of base_mass_kg) / M", 3 / a["M"], 3 / g["M"])
    print()
    print("[CL] CrossLoco's own Aliengo (PARAMETERS.md: 20.638 kg, 44/44/55 N m), same geometry, torques scaled by mass:")
    s = cl_M / a["M"]
    for k, j in enumerate(("hip", "thigh", "calf")):
        print(f"   {j}: effort/M {cl_eff[k] / cl_M:.3f} N m/kg (project {a['eff'][k] / a['M']:.3f}, ratio {a['eff'][k] / a['M'] / (cl_eff[k] / cl_M):.2f}); "
              f"effort/(M g L) {cl_eff[k] / (cl_M * G * a['L']):.3f}")
    for leg, i in (("front", 2), ("rear", 8)):
        print(f"   standing calf torque {leg} {abs(a['tau'][i]) * s:.2f} N m = {abs(a['tau'][i]) * s / cl_eff[2]:.3f} of 55 "
              f"(2 feet: {2 * abs(a['tau'][i]) * s / cl_eff[2]:.3f})")
    print(f"   kp / (M g L) {a['d'].kp / (cl_M * G * a['L']):.3f} 1/rad; calf effort / kp {55 / a['d'].kp:.3f} rad")


if __name__ == "__main__":
    main()
