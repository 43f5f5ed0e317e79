"""A recorded rollout (:class:`crossloco.export.rollout.Recording`) as an animated USD stage.

Layout (Z up, metres, ``timeCodesPerSecond`` = the recording's fps (50), time codes 0 .. T-1 = frames)::

    /World                      Xform (default prim)
        Robot                   Xform, references the robot asset's /<robot> (e.g. /aliengo of assets/aliengo.usda)
            trunk, FR_hip, ...  over: xformOpOrder = [xformOp:translate:pose (double3), xformOp:orient:pose
                                (quatd)], time-sampled: the body's pose relative to the env origin (its colliders
                                follow). Double-precision quaternions: USD turns an orient op into a matrix via
                                acos(w), which amplifies a float's rounding of w ~ 1 to ~1e-4 rad.
            crossloco:jointAngles / crossloco:actions / crossloco:rewards   time-sampled float[] (12, 12, 5)
        Human                   Xform, translate = human_offset (so the two do not overlap)
            joints/<name>       Xform, time-sampled translate (anchored human joint, see crossloco.export.rollout)
                sphere          Sphere, r = 4 cm
            bones               BasisCurves (linear), time-sampled points: one segment per joint -> parent

The asset is referenced by a path relative to the output file when both lie on the same drive (``./..``
anchored, so it resolves from the layer's folder wherever the pair of folders is moved together), else by its
absolute path (``relative_asset=False`` forces absolute). Everything the stage animates plus joint angles,
actions and reward terms also goes to a sidecar ``<stem>.npz`` beside it (:meth:`Recording.save_npz`), named in
the root layer's ``customData`` (``crossloco:sidecar``). Both files are written to temp names in the target
folder and renamed at the end: an error never leaves half a file.

The asset's physics schemas (rigid bodies, joints) come along with the reference: a viewer that simulates
would take over the bodies; usdview, Omniverse with physics stopped, Blender and the test read the animation.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from crossloco.core.io import atomic_output
from crossloco.robot.asset import new_stage
from crossloco.robot.embodiment import default_asset

from .rollout import REWARD_TERMS, Recording

__all__ = ["write_usd", "FORMATS", "sidecar_path", "stage_format"]

FORMATS = ("usda", "usdc")
_SUFFIX_FORMAT = {".usda": "usda", ".usdc": "usdc", ".usd": None}
OP_SUFFIX = "pose"  # xformOp:translate:pose / xformOp:orient:pose; the asset's static ops stay, unused
JOINT_RADIUS = 0.04
BONE_WIDTH = 0.03


def sidecar_path(out_path: str | Path) -> Path:
    """Where :func:`write_usd` puts the ``.npz`` sidecar of ``out_path``."""
    out_path = Path(out_path)
    return out_path.with_suffix(".npz")


def stage_format(out: Path, fmt: str | None) -> str:
    """The USD format a stage at ``out`` is written in: ``fmt`` if given, else its suffix's (``ValueError`` for a
    suffix that is not USD's, or an unknown format)."""
    suffix = out.suffix.lower()
    if suffix not in _SUFFIX_FORMAT:
        raise ValueError(f"{out}: a USD file must end in .usda, .usdc or .usd")
    if fmt is not None and fmt not in FORMATS:
        raise ValueError(f"unknown USD format {fmt!r}: use one of {', '.join(FORMATS)}")
    implied = _SUFFIX_FORMAT[suffix]
    if fmt is not None and implied is not None and fmt != implied:
        raise ValueError(f"{out}: format {fmt!r} does not match the file's suffix {suffix}")
    return fmt or implied or "usdc"


def _asset_ref(asset: Path, out: Path, relative: bool) -> str:
    asset = asset.resolve()
    if relative:
        try:
            rel = os.path.relpath(asset, out.resolve().parent)
        except ValueError:  # another drive (Windows)
            return asset.as_posix()
        rel = Path(rel).as_posix()
        return rel if rel.startswith("../") else f"./{rel}"
    return asset.as_posix()


def _valid_names(names) -> list[str]:
    from pxr import Tf

    out, seen = [], set()
    for n in names:
        v = Tf.MakeValidIdentifier(str(n)) or "joint"
        base, k = v, 1
        while v in seen:
            v, k = f"{base}_{k}", k + 1
        seen.add(v)
        out.append(v)
    return out


def write_usd(recording: Recording, out_path: str | Path, asset_path: str | Path | None = None,
              human_offset=(0.0, 1.0, 0.0), fmt: str | None = None, relative_asset: bool = True,
              sidecar: bool = True) -> Path:
    """Write ``recording`` as an animated stage at ``out_path`` (see the module docstring).

    ``fmt``: ``"usda"`` / ``"usdc"``; None picks it from the suffix (``.usd``: usdc). A format that
    contradicts a ``.usda``/``.usdc`` suffix is a ``ValueError``, as is a recording with no frames or an
    asset without the recording's bodies. Returns ``Path(out_path)``.
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    out = Path(out_path)
    fmt = stage_format(out, fmt)
    asset = Path(asset_path) if asset_path is not None else default_asset()
    if not asset.is_file():
        raise FileNotFoundError(f"{asset}: robot asset not found")
    rec = recording
    T = rec.num_frames
    if T < 1:
        raise ValueError(f"recording of {rec.clip!r} has no frames (terminated: {rec.termination})")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"{out.parent}: no such folder")

    stage = new_stage()
    stage.SetTimeCodesPerSecond(float(rec.fps))
    stage.SetFramesPerSecond(float(rec.fps))
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(T - 1)
    layer = stage.GetRootLayer()
    side = sidecar_path(out)
    layer.documentation = (f"CrossLoco rollout of clip {rec.clip!r}: {T} frames at {rec.fps:g} Hz, ended by "
                           f"{rec.termination}. Robot bodies animated over {asset.name}; human skeleton offset by "
                           f"{tuple(float(v) for v in human_offset)} m.")
    custom = {"crossloco:clip": rec.clip, "crossloco:termination": rec.termination,
              "crossloco:fps": float(rec.fps), "crossloco:reward_terms": ", ".join(REWARD_TERMS)}
    if sidecar:
        custom["crossloco:sidecar"] = side.name
    layer.customLayerData = custom

    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    robot = UsdGeom.Xform.Define(stage, "/World/Robot")
    # composed from the absolute path while in memory; the stored path is swapped in at the end
    root_prim = Sdf.Path(f"/{Sdf.Layer.FindOrOpen(str(asset)).defaultPrim}")  # the robot's prim, /<robot name>
    robot.GetPrim().GetReferences().AddReference(asset.resolve().as_posix(), root_prim)

    # bodies: local = world * parent_world^-1 (Gf row-vector convention); the parent (/World/Robot/..) is static
    times = [Usd.TimeCode(float(t)) for t in range(T)]
    for b, name in enumerate(rec.body_names):
        prim = stage.GetPrimAtPath(f"/World/Robot/{name}")
        if not prim or not prim.IsValid():
            raise ValueError(f"{asset}: no body prim {root_prim}/{name} for the recording's body {name!r}")
        xf = UsdGeom.Xformable(prim)
        parent_inv = UsdGeom.Xformable(prim.GetParent()).ComputeLocalToWorldTransform(Usd.TimeCode.Default()).GetInverse()
        identity = parent_inv == Gf.Matrix4d(1.0)
        xf.ClearXformOpOrder()
        t_op = xf.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble, OP_SUFFIX)
        r_op = xf.AddOrientOp(UsdGeom.XformOp.PrecisionDouble, OP_SUFFIX)
        t_attr, r_attr = t_op.GetAttr(), r_op.GetAttr()
        p, q = rec.body_pos[:, b], rec.body_quat[:, b]
        with Sdf.ChangeBlock():
            for k, tc in enumerate(times):
                x, y, z, w = (float(v) for v in q[k])
                pos = Gf.Vec3d(*(float(v) for v in p[k]))
                rot = Gf.Quatd(w, x, y, z)
                if not identity:
                    m = Gf.Matrix4d().SetRotate(Gf.Rotation(rot)).SetTranslateOnly(pos) * parent_inv
                    pos, rot = m.ExtractTranslation(), m.ExtractRotationQuat()
                t_attr.Set(pos, tc)
                r_attr.Set(rot, tc)

    rp = robot.GetPrim()
    per_frame = (("crossloco:jointAngles", rec.joint_angles, "rad, FR, FL, RR, RL x hip, thigh, calf"),
                 ("crossloco:actions", rec.actions, "raw policy actions, JOINT order"),
                 ("crossloco:rewards", rec.rewards, ", ".join(REWARD_TERMS)))
    for attr_name, values, doc in per_frame:
        attr = rp.CreateAttribute(attr_name, Sdf.ValueTypeNames.FloatArray, custom=True)
        attr.SetDocumentation(doc)
        with Sdf.ChangeBlock():
            for k, tc in enumerate(times):
                attr.Set(Vt.FloatArray([float(v) for v in values[k]]), tc)

    # the human: one Xform + Sphere per joint, one linear BasisCurves for the bones
    human = UsdGeom.Xform.Define(stage, "/World/Human")
    human.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*(float(v) for v in human_offset)))
    UsdGeom.Scope.Define(stage, "/World/Human/joints")
    hp = rec.human_pos
    names = _valid_names(rec.human_names)
    color = Vt.Vec3fArray([Gf.Vec3f(0.12, 0.47, 0.71)])
    for j, name in enumerate(names):
        jx = UsdGeom.Xform.Define(stage, f"/World/Human/joints/{name}")
        jx.GetPrim().SetCustomDataByKey("crossloco:source_name", str(rec.human_names[j]))
        attr = jx.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).GetAttr()
        with Sdf.ChangeBlock():
            for k, tc in enumerate(times):
                attr.Set(Gf.Vec3d(*(float(v) for v in hp[k, j])), tc)
        sph = UsdGeom.Sphere.Define(stage, f"/World/Human/joints/{name}/sphere")
        sph.CreateRadiusAttr(JOINT_RADIUS)
        sph.CreateDisplayColorAttr(color)
    bones = [(j, int(p)) for j, p in enumerate(rec.human_parents) if p >= 0]
    if bones:
        curves = UsdGeom.BasisCurves.Define(stage, "/World/Human/bones")
        curves.CreateTypeAttr(UsdGeom.Tokens.linear)
        curves.CreateCurveVertexCountsAttr(Vt.IntArray([2] * len(bones)))
        curves.CreateWidthsAttr(Vt.FloatArray([BONE_WIDTH]))
        curves.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        curves.CreateDisplayColorAttr(color)
        pts = curves.CreatePointsAttr()
        seg = np.array(bones).reshape(-1)
        lo, hi = hp.reshape(-1, 3).min(0), hp.reshape(-1, 3).max(0)
        curves.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*(lo - BONE_WIDTH).tolist()), Gf.Vec3f(*(hi + BONE_WIDTH).tolist())]))
        with Sdf.ChangeBlock():
            for k, tc in enumerate(times):
                pts.Set(Vt.Vec3fArray.FromNumpy(hp[k, seg].astype(np.float32)), tc)

    final = Sdf.Layer.CreateAnonymous(".usda")
    final.TransferContent(layer)  # no stage on this copy: the relative path is not composed from memory
    final.GetPrimAtPath("/World/Robot").referenceList.ClearEdits()
    final.GetPrimAtPath("/World/Robot").referenceList.prependedItems = [
        Sdf.Reference(_asset_ref(asset, out, relative_asset), root_prim)]

    if sidecar:
        with atomic_output(side) as tmp_side, atomic_output(out) as tmp:
            rec.save_npz(tmp_side)
            _export(final, tmp, fmt, out)
        set_default_mode(side)
    else:
        with atomic_output(out) as tmp:
            _export(final, tmp, fmt, out)
    set_default_mode(out)
    return out


def set_default_mode(path: str | Path) -> None:
    """Give a file written through a ``mkstemp`` temp (mode 0600) the mode a plain ``open`` would (0666 & ~umask)."""
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(path, 0o666 & ~umask)
    except OSError:
        pass


def _export(layer, tmp: Path, fmt: str, out: Path) -> None:
    if not layer.Export(str(tmp), args={"format": fmt}):
        raise OSError(f"{out}: USD export failed")
