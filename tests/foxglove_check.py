"""Reads a pipesnake log's Foxglove channels with the official MCAP reader (PyPI `mcap`) and
decodes every message by the protobuf schema the log itself carries (PyPI `protobuf`), as
Foxglove does, then checks them against the stack's own channels. Prints JSON: counts, and a list
of problems (empty when the log is right). Used by tests/stack.rs.

Checked:
- every channel of a `foxglove.*` schema is protobuf with a FileDescriptorSet that decodes it;
- one /tf message per joint_targets message, stamped like it, each with the target tree
  (links 1..2n) and, once servo states come, the present tree; every frame's parent exists;
- /scene/pipe has an entity per fitting of the attached scenario's route, and the curve;
- /scene/robot has every link of both trees, each locked to a frame that /tf gives.
"""
import json
import sys
import tomllib

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

path = sys.argv[1]
problems = []
out = {"channels": {}, "problems": problems}
pools = {}


def decoder(schema):
    if schema.id not in pools:
        fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
        pool = descriptor_pool.DescriptorPool()
        for f in fds.file:
            pool.Add(f)
        pools[schema.id] = message_factory.GetMessageClass(
            pool.FindMessageTypeByName(schema.name)
        )
    return pools[schema.id]


targets_stamps = []
tf = []
pipe = []
robot = []
servo_first = None
scenario = None
with open(path, "rb") as f:
    reader = make_reader(f)
    for att in reader.iter_attachments():
        if att.name == "scenario.toml":
            scenario = tomllib.loads(att.data.decode())
with open(path, "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        topic = channel.topic
        out["channels"][topic] = out["channels"].get(topic, 0) + 1
        if schema.name.startswith("foxglove."):
            if schema.encoding != "protobuf" or channel.message_encoding != "protobuf":
                problems.append(f"{topic}: {schema.encoding}/{channel.message_encoding}")
                continue
            msg = decoder(schema).FromString(message.data)
            if topic == "/tf":
                tf.append(msg)
            elif topic == "/scene/pipe":
                pipe.append(msg)
            elif topic == "/scene/robot":
                robot.append(msg)
        elif topic == "joint_targets":
            m = json.loads(message.data)
            targets_stamps.append((m["header"]["stamp_ns"], m["units"]))
        elif topic == "servo_state" and servo_first is None:
            servo_first = json.loads(message.data)["header"]["stamp_ns"]

if len(tf) != len(targets_stamps):
    problems.append(f"{len(tf)} /tf messages for {len(targets_stamps)} joint_targets")
units = targets_stamps[0][1] if targets_stamps else 0
frames_seen = set()
present_ticks = 0
for k, (msg, (stamp, n)) in enumerate(zip(tf, targets_stamps)):
    names = {t.child_frame_id: t for t in msg.transforms}
    frames_seen.update(names)
    want_target = {f"target/link{i}" for i in range(1, 2 * n + 1)}
    want_present = {f"present/link{i}" for i in range(1, 2 * n + 1)}
    if not want_target <= set(names):
        problems.append(f"/tf {k}: target tree incomplete: {sorted(want_target - set(names))[:3]}")
    if servo_first is not None and stamp > servo_first + 50_000_000:
        if not want_present <= set(names):
            problems.append(f"/tf {k}: present tree missing after servo states came")
        else:
            present_ticks += 1
    for t in msg.transforms:
        ts = t.timestamp.seconds * 1_000_000_000 + t.timestamp.nanos
        if ts != stamp:
            problems.append(f"/tf {k}: {t.child_frame_id} stamped {ts}, its targets {stamp}")
            break
        if t.parent_frame_id != "pipe" and t.parent_frame_id not in names:
            problems.append(f"/tf {k}: {t.child_frame_id}'s parent {t.parent_frame_id} absent")
            break
    if len(problems) > 20:
        break
out["tf"] = len(tf)
out["present_ticks"] = present_ticks
out["units"] = units

fittings = len(scenario["route"]["fittings"]) if scenario else 0
out["fittings"] = fittings
if not pipe:
    problems.append("no /scene/pipe message")
for k, msg in enumerate(pipe):
    ids = {e.id for e in msg.entities}
    want = {f"pipe/fitting{i}" for i in range(1, fittings + 1)} | {"curve"}
    if not want <= ids:
        problems.append(f"/scene/pipe {k}: missing {sorted(want - ids)}")
    for e in msg.entities:
        if e.id.startswith("pipe/fitting") and not (e.triangles and e.triangles[0].indices):
            problems.append(f"/scene/pipe {k}: {e.id} has no tube")
out["pipe"] = len(pipe)
out["pipe_entities"] = sorted({e.id for m in pipe[:1] for e in m.entities})

if not robot:
    problems.append("no /scene/robot message")
for k, msg in enumerate(robot):
    ids = {e.id for e in msg.entities}
    want = {f"{t}/link{i}" for t in ("present", "target") for i in range(1, 2 * units + 1)}
    if ids != want:
        problems.append(f"/scene/robot {k}: entities {sorted(ids ^ want)[:4]} differ")
    for e in msg.entities:
        if not e.frame_locked or e.frame_id not in frames_seen:
            problems.append(f"/scene/robot {k}: {e.id} not locked to a /tf frame ({e.frame_id})")
            break
        wheels = len(e.cylinders)
        link = int(e.id.split("link")[1])
        if wheels != (2 if link % 2 == 0 else 0):
            problems.append(f"/scene/robot {k}: {e.id} has {wheels} wheels")
            break
out["robot"] = len(robot)
print(json.dumps(out))
