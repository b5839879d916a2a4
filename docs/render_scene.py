"""Draws a pipesnake log's Foxglove channels at one instant, the way Foxglove's 3-D panel composes
them: each /tf transform chained up to the frame `pipe`, every /scene/robot entity placed in its
frame, the pipe's tubes and the target curve from /scene/pipe. Only what the log's own Foxglove
channels say is drawn (decoded by the protobuf schemas in the file), so the picture is a check of
those channels as much as a view of the run. It is not a screenshot of Foxglove.

    python3 docs/render_scene.py LOG.mcap --at SECONDS --out scene.png

Needs PyPI's mcap, protobuf and matplotlib.
"""
import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("log")
ap.add_argument("--at", type=float, default=60.0, help="seconds after the first message")
ap.add_argument("--out", default="scene.png")
args = ap.parse_args()

classes = {}


def decode(schema, data):
    if schema.id not in classes:
        fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
        pool = descriptor_pool.DescriptorPool()
        for f in fds.file:
            pool.Add(f)
        classes[schema.id] = message_factory.GetMessageClass(
            pool.FindMessageTypeByName(schema.name)
        )
    return classes[schema.id].FromString(data)


first = None
tf = pipe = robot = None
with open(args.log, "rb") as f:
    for schema, channel, msg in make_reader(f).iter_messages(log_time_order=True):
        first = msg.log_time if first is None else first
        if msg.log_time - first > args.at * 1e9:
            break
        if channel.topic == "/tf":
            tf = decode(schema, msg.data)
        elif channel.topic == "/scene/pipe":
            pipe = decode(schema, msg.data)
        elif channel.topic == "/scene/robot":
            robot = decode(schema, msg.data)
if tf is None or pipe is None or robot is None:
    raise SystemExit(f"{args.log}: no /tf, /scene/pipe or /scene/robot before {args.at} s")


def rot(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


local = {t.child_frame_id: (t.parent_frame_id, rot(t.rotation),
                            np.array([t.translation.x, t.translation.y, t.translation.z]))
         for t in tf.transforms}
world = {"pipe": (np.eye(3), np.zeros(3))}


def pose(frame):
    if frame not in world:
        parent, r, p = local[frame]
        pr, pp = pose(parent)
        world[frame] = (pr @ r, pp + pr @ p)
    return world[frame]


def place(frame, prim_pose, pts):
    r, p = pose(frame)
    pr = rot(prim_pose.orientation)
    pp = np.array([prim_pose.position.x, prim_pose.position.y, prim_pose.position.z])
    return (r @ (pr @ pts.T + pp[:, None])).T + p


fig = plt.figure(figsize=(12, 7.5), dpi=110)
ax = fig.add_subplot(projection="3d")
lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
for e in pipe.entities:
    for t in e.triangles:
        pts = np.array([[p.x, p.y, p.z] for p in t.points])
        idx = np.array(t.indices).reshape(-1, 3)
        ax.add_collection3d(Poly3DCollection(pts[idx], facecolor=(0.72, 0.74, 0.8, 0.06),
                                             edgecolor=(0.5, 0.5, 0.55, 0.05), linewidth=0.2))
        lo, hi = np.minimum(lo, pts.min(0)), np.maximum(hi, pts.max(0))
    for line in e.lines:
        pts = np.array([[p.x, p.y, p.z] for p in line.points])
        c = line.color
        ax.plot(*pts.T, color=(c.r, c.g, c.b), linewidth=1.5 if e.id == "curve" else 0.6,
                alpha=0.9 if e.id == "curve" else 0.4)

unit_cube = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
faces = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
theta = np.linspace(0, 2 * np.pi, 24)
for e in robot.entities:
    for c in e.cubes:
        s = np.array([c.size.x, c.size.y, c.size.z])
        pts = place(e.frame_id, c.pose, unit_cube * s)
        col = c.color
        ax.add_collection3d(Poly3DCollection([pts[f] for f in faces],
                                             facecolor=(col.r, col.g, col.b, col.a * 0.8),
                                             edgecolor=(0.2, 0.2, 0.25, col.a * 0.5),
                                             linewidth=0.3))
    for c in e.cylinders:
        # The cylinder's axis is its z; its rim circles at ±height/2.
        rim = []
        for zc in (-c.size.z / 2, c.size.z / 2):
            rim.append(np.stack([np.cos(theta) * c.size.x / 2, np.sin(theta) * c.size.y / 2,
                                 np.full_like(theta, zc)], 1))
        col = c.color
        for ring in rim:
            ax.add_collection3d(Poly3DCollection([place(e.frame_id, c.pose, ring)],
                                                 facecolor=(col.r, col.g, col.b, col.a),
                                                 edgecolor=(0.1, 0.1, 0.1, col.a * 0.6),
                                                 linewidth=0.3))

# Framed on the robot (the whole pipe makes it a few pixels), the pipe around it.
body = np.array([pose(f)[1] for f in local])
centre = (body.min(0) + body.max(0)) / 2
span = (body.max(0) - body.min(0)).max() / 2 + 0.12
ax.set_xlim(centre[0] - span, centre[0] + span)
ax.set_ylim(centre[1] - span, centre[1] + span)
ax.set_zlim(centre[2] - span, centre[2] + span)
ax.set_box_aspect((1, 1, 1))
ax.view_init(elev=14, azim=-58)
ax.set_xlabel("x (m)")
ax.set_ylabel("y (m)")
ax.set_zlabel("z (m)")
modes = sorted({kv.value for e in robot.entities for kv in e.metadata if kv.key == "mode"})
ax.set_title(
    f"{args.log.split('/')[-1]} at {args.at:.0f} s: the log's /tf, /scene/robot and /scene/pipe "
    f"as composed by docs/render_scene.py\n(not a Foxglove screenshot) — wheels by mode: "
    "anti-slip orange, extending yellow, normal green, contracting purple; target posture blue",
    fontsize=9,
)
fig.tight_layout()
fig.savefig(args.out)
print(f"{args.out}: {len(tf.transforms)} frames, {len(robot.entities)} robot entities, "
      f"{len(pipe.entities)} pipe entities; modes {modes}")
