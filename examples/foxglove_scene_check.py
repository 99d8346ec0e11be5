"""Draw the rig from a log's Foxglove channels alone (/rig/scene, /rig/transforms and
/sensor/rays/scene), as a side view at the start and 40 ms before contact: a check that the
geometry, the frames and the rays that Foxglove's 3D panel gets are where the rig is.

    python examples/foxglove_scene_check.py docs/foxglove_scene_check.png
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms  # noqa: E402
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

import paci_mujoco as pm  # noqa: E402


def read(log: Path):
    scene, tfs, rays = None, [], []
    with open(log, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic == "/rig/scene":
                scene = SceneUpdate.FromString(message.data)
            elif channel.topic == "/rig/transforms":
                tfs.append((message.log_time, FrameTransforms.FromString(message.data)))
            elif channel.topic == "/sensor/rays/scene":
                rays.append((message.log_time, SceneUpdate.FromString(message.data)))
    return scene, tfs, rays


def draw(ax, scene, tfs, rays, t_s: float) -> None:
    ns = round(t_s * 1e9)
    tf = min(tfs, key=lambda x: abs(x[0] - ns))[1]
    frames = {x.child_frame_id: np.array([x.translation.x, x.translation.y, x.translation.z])
              for x in tf.transforms}
    frames["world"] = np.zeros(3)
    for e in scene.entities:
        o = frames[e.frame_id]
        for cube in e.cubes:
            p = o + [cube.pose.position.x, cube.pose.position.y, cube.pose.position.z]
            c = (cube.color.r, cube.color.g, cube.color.b)
            ax.add_patch(plt.Rectangle((p[0] - cube.size.x / 2, p[2] - cube.size.z / 2),
                                       cube.size.x, cube.size.z, fc=c, ec="k", lw=0.3))
        for sph in e.spheres:
            p = o + [sph.pose.position.x, sph.pose.position.y, sph.pose.position.z]
            c = (sph.color.r, sph.color.g, sph.color.b)
            ax.add_patch(plt.Circle((p[0], p[2]), sph.size.x / 2, fc=c, ec="k", lw=0.3))
    lines = min(rays, key=lambda x: abs(x[0] - ns))[1].entities[0]
    pts = np.array([[q.x, q.y, q.z] for q in lines.lines[0].points]) + frames[lines.frame_id]
    for a, b in zip(pts[0::2][::20], pts[1::2][::20], strict=True):  # every 20th ray
        ax.plot([a[0], b[0]], [a[2], b[2]], color="orange", lw=0.3)
    ax.set_xlim(-0.25, 0.3)
    ax.set_ylim(-0.04, 0.06)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_title(f"t = {t_s:.3f} s", fontsize=9)


def main() -> None:
    out = sys.argv[1] if len(sys.argv) > 1 else "foxglove_scene_check.png"
    sc = pm.load_scenario("table3_position_mode", {"obstacle.color": "gray2"})
    result = pm.Simulation(sc, seed=1, rays_rate_hz=50.0).run()
    log = Path(tempfile.mkdtemp()) / "scene.mcap"
    pm.write_mcap(log, result)
    scene, tfs, rays = read(log)
    fig, axes = plt.subplots(2, 1, figsize=(10, 5))
    for ax, t in zip(axes, (0.0, result.meta["contact_time_s"] - 0.04), strict=True):
        draw(ax, scene, tfs, rays, t)
    fig.suptitle("The rig drawn from /rig/scene, /rig/transforms and /sensor/rays/scene alone "
                 "(side view)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
