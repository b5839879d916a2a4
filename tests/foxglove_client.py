"""A Foxglove WebSocket client (protocol foxglove.sdk.v1, PyPI `websockets`) against a live
pipesnake-foxglove: connects, reads the server's info and channel advertisements, subscribes to
the scene's and the stack's channels, decodes what arrives (protobuf by the advertised schema,
JSON as JSON), then tries to publish into the stack (advertise a client channel and send on it)
and reports how the server answered. Prints JSON. Used by tests/stack.rs.

    python3 tests/foxglove_client.py ws://127.0.0.1:PORT SECONDS
"""
import asyncio
import base64
import json
import struct
import sys
import time

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

url, seconds = sys.argv[1], float(sys.argv[2])
WANT = ["/tf", "/scene/pipe", "/scene/robot", "plan", "joint_targets"]


def proto_class(name, schema_b64):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


async def main():
    out = {"server_info": None, "channels": {}, "received": {}, "tf_frames": 0,
           "pipe_entities": [], "statuses": [], "plan_ticks": [], "error": None}
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        out["subprotocol"] = ws.subprotocol
        subs = {}
        decoders = {}
        deadline = time.monotonic() + seconds
        published = False
        next_sub = 1
        while time.monotonic() < deadline:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except asyncio.TimeoutError:
                raw = None
            if isinstance(raw, str):
                msg = json.loads(raw)
                op = msg.get("op")
                if op == "serverInfo":
                    out["server_info"] = msg
                elif op == "advertise":
                    req = []
                    for ch in msg["channels"]:
                        out["channels"][ch["topic"]] = [ch["schemaName"], ch["encoding"]]
                        if ch["topic"] in WANT:
                            subs[next_sub] = ch["topic"]
                            if ch["encoding"] == "protobuf":
                                decoders[ch["topic"]] = proto_class(ch["schemaName"], ch["schema"])
                            req.append({"id": next_sub, "channelId": ch["id"]})
                            next_sub += 1
                    if req:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": req}))
                elif op == "status":
                    out["statuses"].append(msg)
            elif isinstance(raw, bytes) and raw[0] == 0x01:
                sub_id, log_time = struct.unpack_from("<IQ", raw, 1)
                data = raw[13:]
                topic = subs.get(sub_id)
                out["received"][topic] = out["received"].get(topic, 0) + 1
                if topic in decoders:
                    m = decoders[topic].FromString(data)
                    if topic == "/tf":
                        out["tf_frames"] = max(out["tf_frames"], len(m.transforms))
                    elif topic == "/scene/pipe" and not out["pipe_entities"]:
                        out["pipe_entities"] = sorted(e.id for e in m.entities)
                elif topic == "plan":
                    out["plan_ticks"].append(json.loads(data)["header"]["tick"])
            # Once the scene flows, try to command the robot: an operator command with the
            # enable button held, on a channel of our own.
            if not published and out["received"].get("/tf", 0) > 5:
                published = True
                await ws.send(json.dumps({"op": "advertise", "channels": [
                    {"id": 7, "topic": "operator", "encoding": "json",
                     "schemaName": "pipesnake/OperatorCommand/v3"}]}))
                cmd = json.dumps({"enable": 1, "head_speed_m_s": 0.5}).encode()
                await ws.send(b"\x01" + struct.pack("<I", 7) + cmd)
            if published and out["statuses"] and all(out["received"].get(t) for t in WANT):
                break
    out["plan_ticks"] = [min(out["plan_ticks"] or [0]), max(out["plan_ticks"] or [0])]
    print(json.dumps(out))


asyncio.run(main())
