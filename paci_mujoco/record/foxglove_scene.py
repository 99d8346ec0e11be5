"""The rig's geometry for Foxglove's 3D panel: `foxglove.SceneUpdate` messages.

`scene_update(meta)` turns ``meta["scene"]`` (the box, sphere and cylinder geoms of every body,
as `Rig.scene_description` records them) into one SceneUpdate with one entity per body. A
moving body's entity is drawn in that body's frame (``frame_id`` = the body's name,
``frame_locked``), so it moves with the body's transform on `/rig/transforms`; the fixed
parts (the rail) are drawn in ``world``. The message is written once, at time 0, and never
expires.

`ray_update(rays, r, plant_origin_m)` draws the photoreflector's rays of ray sample ``r``
as one line list in the plant table's frame: each ray from its LED to where it hit (a miss
is left out).

The frame tree is ``world`` -> each moving body (``plant_table``, ``obstacle_table``,
``force_sensor``, ``attachment``); no frame is its own parent.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

# A Foxglove layout that opens a log with the 3D view and the force, proximity, f_p and position
# plots (Foxglove: Layouts > Import from file).
LAYOUT_FILE = Path(__file__).resolve().parent.parent / "data" / "foxglove_layout.json"
WORLD = "world"
SCENE_ENTITY_PREFIX = "rig/"
RAYS_ENTITY = "sensor/rays"
RAYS_COLOR = (1.0, 0.35, 0.1, 0.6)  # the LEDs' near infrared, drawn orange


def quaternion_wxyz(mat: Any) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z), w >= 0, of a 3x3 rotation matrix (nested lists or nine
    numbers, row-major like MuJoCo's geom_xmat), by MuJoCo's own `mju_mat2Quat`. The one
    conversion of the recorders: Foxglove takes it as is, Rerun as (x, y, z, w)."""
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(mat, dtype=np.float64).reshape(9))
    if q[0] < 0:
        q = -q
    return tuple(float(c) for c in q)


def _pose(prim: Any, pos: Any, mat: Any) -> None:
    prim.pose.position.x, prim.pose.position.y, prim.pose.position.z = (float(c) for c in pos)
    w, x, y, z = quaternion_wxyz(mat if mat is not None else np.eye(3))
    o = prim.pose.orientation
    o.w, o.x, o.y, o.z = w, x, y, z


def _color(prim: Any, rgba: Any) -> None:
    r, g, b, a = (float(c) for c in (list(rgba) + [1.0] * 4)[:4])
    prim.color.r, prim.color.g, prim.color.b, prim.color.a = r, g, b, a


def moving_bodies(meta: dict[str, Any]) -> list[str]:
    """The bodies that get a frame of their own (every body but ``world``)."""
    bodies = (meta.get("scene") or {}).get("bodies") or {}
    return [name for name in bodies if name != WORLD]


def scene_update(meta: dict[str, Any], ns: int = 0) -> SceneUpdate:
    """One SceneUpdate with the geometry of every body of ``meta["scene"]``."""
    msg = SceneUpdate()
    bodies = (meta.get("scene") or {}).get("bodies") or {}
    for name, body in bodies.items():
        ent = msg.entities.add()
        ent.id = SCENE_ENTITY_PREFIX + name
        ent.timestamp.seconds, ent.timestamp.nanos = divmod(int(ns), 1_000_000_000)
        if name == WORLD:
            ent.frame_id = WORLD
            offset = np.asarray(body.get("origin_m", (0.0, 0.0, 0.0)), dtype=float)
        else:
            ent.frame_id = name
            ent.frame_locked = True
            offset = np.zeros(3)
        for geom in body.get("geoms", []):
            size = [float(c) for c in geom["size"]]
            pos = np.asarray(geom.get("pos", (0.0, 0.0, 0.0)), dtype=float) + offset
            mat = geom.get("mat")
            kind = geom["type"]
            if kind == "box":
                prim = ent.cubes.add()
                prim.size.x, prim.size.y, prim.size.z = (2.0 * c for c in size[:3])
            elif kind == "sphere":
                prim = ent.spheres.add()
                prim.size.x = prim.size.y = prim.size.z = 2.0 * size[0]
            elif kind == "cylinder":  # MuJoCo: radius, half-length along the geom's z
                prim = ent.cylinders.add()
                prim.size.x = prim.size.y = 2.0 * size[0]
                prim.size.z = 2.0 * size[1]
                prim.bottom_scale = prim.top_scale = 1.0
            else:
                continue
            _pose(prim, pos, mat)
            _color(prim, geom.get("rgba", (0.7, 0.7, 0.7, 1.0)))
        ent.metadata.add(key="geoms", value=", ".join(g["name"] for g in body.get("geoms", [])))
    return msg


def ray_update(rays: dict[str, np.ndarray], r: int, plant_origin_m: Any, ns: int,
               frame_id: str = "plant_table") -> SceneUpdate:
    """The rays of ray sample ``r`` as one LINE_LIST in the plant table's frame."""
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive

    msg = SceneUpdate()
    ent = msg.entities.add(id=RAYS_ENTITY, frame_id=frame_id, frame_locked=True)
    ent.timestamp.seconds, ent.timestamp.nanos = divmod(int(ns), 1_000_000_000)
    origin = np.asarray(rays["origin_m"], dtype=float) - np.asarray(plant_origin_m, dtype=float)
    dirs = np.asarray(rays["dir"], dtype=float)
    idx = np.asarray(rays["origin_index"], dtype=int)
    dist = np.asarray(rays["dist_m"][r], dtype=float)
    hit = np.isfinite(dist)
    start = origin[idx[hit]]
    end = start + dirs[hit] * dist[hit, None]
    line = ent.lines.add(type=LinePrimitive.Type.LINE_LIST, thickness=1.0, scale_invariant=True)
    _pose(line, (0.0, 0.0, 0.0), None)
    _color(line, RAYS_COLOR)
    pts = np.empty((2 * len(start), 3))
    pts[0::2], pts[1::2] = start, end
    for x, y, z in pts.tolist():
        line.points.add(x=x, y=y, z=z)
    return msg
