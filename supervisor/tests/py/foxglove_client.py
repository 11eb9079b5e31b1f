"""A Foxglove WebSocket client written against the protocol's published spec (ws-protocol,
subprotocol `foxglove.sdk.v1`), with PyPI `websockets` only: it checks the wire, not the foxglove
crate against itself.

    foxglove_client.py URL SECONDS [--stall SECONDS]

Connects to URL, reads `serverInfo` and the `advertise` messages, subscribes to /state and
/scene, then decodes the binary Message Data frames (opcode 0x01: u32 LE subscription id, u64
LE log time, payload) for SECONDS. /state is JSON; /scene is a protobuf `foxglove.SceneUpdate`,
decoded by hand (scene_pb.py). With --stall it stops reading for that long after the first
frame (a stalled viewer, on a 4 KiB receive buffer). Prints one JSON object: the advertised
channels, the /state messages (tick, t, q, qr, e, the time each arrived), the /scene messages
decoded (tick; per entity its points, colour and spheres), how many frames were read in all,
and whether the server closed the connection (the run ended).
"""

import asyncio
import json
import socket
import struct
import sys
import time

import websockets

from scene_pb import scene_summary

OP_MESSAGE_DATA = 0x01


async def main(url, seconds, stall):
    out = {"server": None, "channels": [], "state": [], "scene": [], "frames": 0, "closed": False}
    sock = None
    if stall > 0:
        # A stalled viewer on a small receive buffer, so that the server's side fills up.
        host, port = url.removeprefix("ws://").rsplit(":", 1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect((host, int(port)))
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None, max_queue=1, sock=sock) as ws:
        channels = {}
        # serverInfo, then advertise (possibly several) until /state and /scene are known.
        deadline = time.monotonic() + 10
        while not ({"/state", "/scene"} <= {c["topic"] for c in channels.values()}):
            if time.monotonic() > deadline:
                raise SystemExit(f"no /state and /scene advertised within 10 s: {sorted(c['topic'] for c in channels.values())}")
            msg = await asyncio.wait_for(ws.recv(), timeout=10)
            if isinstance(msg, bytes):
                continue
            m = json.loads(msg)
            if m.get("op") == "serverInfo":
                out["server"] = m.get("name")
            elif m.get("op") == "advertise":
                for c in m["channels"]:
                    channels[c["id"]] = c
        out["channels"] = sorted(
            ({"topic": c["topic"], "encoding": c["encoding"], "schemaName": c["schemaName"],
              "schemaEncoding": c.get("schemaEncoding")} for c in channels.values()),
            key=lambda c: c["topic"],
        )
        by_topic = {c["topic"]: cid for cid, c in channels.items()}
        subs = {1: "/state", 2: "/scene"}
        await ws.send(json.dumps({
            "op": "subscribe",
            "subscriptions": [{"id": sid, "channelId": by_topic[topic]} for sid, topic in subs.items()],
        }))
        start = None
        scenes = []
        stalled = stall == 0
        while True:
            left = seconds - (time.monotonic() - start) if start is not None else 10
            if left <= 0:
                break
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=left)
            except asyncio.TimeoutError:
                break
            except websockets.exceptions.ConnectionClosed:
                # The run ended and its server with it.
                out["closed"] = True
                break
            if not isinstance(msg, bytes) or msg[0] != OP_MESSAGE_DATA:
                continue
            now = time.monotonic()
            if start is None:
                start = now
            sid, log_time = struct.unpack_from("<IQ", msg, 1)
            payload = msg[13:]
            out["frames"] += 1
            if subs.get(sid) == "/state":
                s = json.loads(payload)
                out["state"].append({"tick": s["tick"], "t": s["t"], "q": s["q"], "qr": s["qr"], "e": s["e"], "at": now})
            elif subs.get(sid) == "/scene":
                # Decoded after the reading, so that the client keeps up.
                scenes.append(bytes(payload))
            if not stalled:
                stalled = True
                await asyncio.sleep(stall)
    out["scene"] = [scene_summary(p) for p in scenes]
    print(json.dumps(out))


if __name__ == "__main__":
    args = sys.argv[1:]
    stall = 0.0
    if "--stall" in args:
        i = args.index("--stall")
        stall = float(args[i + 1])
        del args[i:i + 2]
    asyncio.run(main(args[0], float(args[1]), stall))
