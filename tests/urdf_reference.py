"""An independent reading of the URDF for tests: plain ElementTree and NumPy, none of crossloco.robot.urdf."""

import xml.etree.ElementTree as ET

import numpy as np


def _rpy(rpy):
    r, p, y = rpy
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _origin(e):
    o = e.find("origin")
    xyz = np.array([float(v) for v in o.get("xyz", "0 0 0").split()]) if o is not None else np.zeros(3)
    rpy = np.array([float(v) for v in o.get("rpy", "0 0 0").split()]) if o is not None else np.zeros(3)
    return _rpy(rpy), xyz


def read(path):
    """Movable joints in file order and, at q = 0, every link's mass, world COM and world inertia (links
    with an <inertial>; ``world`` is the URDF root link's frame)."""
    root = ET.parse(path).getroot()
    joints = []
    for j in root.findall("joint"):
        if j.get("type") in ("revolute", "continuous"):
            lim = j.find("limit")
            joints.append(
                dict(
                    name=j.get("name"),
                    type=j.get("type"),
                    lower=float(lim.get("lower", "nan")),
                    upper=float(lim.get("upper", "nan")),
                    effort=float(lim.get("effort")),
                    velocity=float(lim.get("velocity")),
                )
            )

    frames = _world_frames(root)
    links = []
    for l in root.findall("link"):
        inertial = l.find("inertial")
        if inertial is None:
            continue
        m = float(inertial.find("mass").get("value"))
        e = inertial.find("inertia")
        v = {k: float(e.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        I = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
        Rw, pw = frames[l.get("name")]
        Ri, pi = _origin(inertial)
        R = Rw @ Ri
        links.append(dict(name=l.get("name"), mass=m, com=Rw @ pi + pw, inertia=R @ I @ R.T))
    return joints, links


def whole_body(links):
    """Total mass, COM and inertia about the COM of a set of (mass, com, inertia) at one pose."""
    M = sum(l["mass"] for l in links)
    c = sum(l["mass"] * l["com"] for l in links) / M
    I = np.zeros((3, 3))
    for l in links:
        d = l["com"] - c
        I += l["inertia"] + l["mass"] * (d @ d * np.eye(3) - np.outer(d, d))
    return M, c, I


def quat_to_matrix(q):
    """Rotation matrix of a unit quaternion given as (x, y, z, w)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _world_frames(root):
    """Every link's frame (R, p) at q = 0 in the URDF root link's frame, composed down the joints."""
    parent_joint = {j.find("child").get("link"): j for j in root.findall("joint")}
    frames = {}

    def world(link):
        if link not in frames:
            if link not in parent_joint:
                frames[link] = (np.eye(3), np.zeros(3))
            else:
                j = parent_joint[link]
                Rp, pp = world(j.find("parent").get("link"))
                R, p = _origin(j)
                frames[link] = (Rp @ R, Rp @ p + pp)
        return frames[link]

    for l in root.findall("link"):
        world(l.get("name"))
    return frames


def tree(path):
    """The raw kinematic tree at q = 0: ``(frames, joints, spheres)`` with every link's world frame ``(R, p)``,
    every joint (fixed ones too) as ``name -> dict(type, parent, child, origin=world position)``, and each
    link's sphere collider radii."""
    root = ET.parse(path).getroot()
    frames = _world_frames(root)
    joints = {
        j.get("name"): dict(type=j.get("type"), parent=j.find("parent").get("link"), child=j.find("child").get("link"),
                            origin=frames[j.find("child").get("link")][1])
        for j in root.findall("joint")
    }
    spheres = {
        l.get("name"): [float(s.get("radius")) for s in l.findall("collision/geometry/sphere")] for l in root.findall("link")
    }
    return frames, joints, spheres


def fixed_group(path, link):
    """``link`` and every link hanging below it through fixed joints only: what merging folds into it."""
    root = ET.parse(path).getroot()
    below = {}
    for j in root.findall("joint"):
        if j.get("type") == "fixed":
            below.setdefault(j.find("parent").get("link"), []).append(j.find("child").get("link"))
    group, todo = [], [link]
    while todo:
        name = todo.pop()
        group.append(name)
        todo.extend(below.get(name, []))
    return group
