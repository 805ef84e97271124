"""A Foxglove WebSocket client for the bridge test, run as its own process:

    python -m tests.foxglove_client --url ws://127.0.0.1:PORT --out OUT.json --ready FILE --stop FILE --seconds S

It connects with the protocol's subprotocol: it offers ``foxglove.websocket.v1`` (the protocol's original name) and
``foxglove.sdk.v1`` (the same protocol under the name the official SDK's server, since its 1.x bridges, accepts
alone: it refuses ``foxglove.websocket.v1`` with HTTP 400), and records which one the server chose. It subscribes to every channel the server
advertises (when it advertises it), and records the channels and every message it gets (JSON payloads decoded,
foxglove.FrameTransform decoded from its protobuf wire format by hand: no protobuf package needed). It writes OUT
when FILE ``--stop`` appears or after ``--seconds``, whichever is first: bounded in time and in messages kept.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import struct
import time
from pathlib import Path

import websockets

MAX_PER_TOPIC = 20_000
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        if not b & 0x80:
            return value, i
        shift += 7


def _fields(buf: bytes) -> dict[int, object]:
    """The fields of one protobuf message (last value of each field number)."""
    out, i = {}, 0
    while i < len(buf):
        key, i = _varint(buf, i)
        num, wire = key >> 3, key & 7
        if wire == 0:
            out[num], i = _varint(buf, i)
        elif wire == 1:
            out[num] = struct.unpack_from("<d", buf, i)[0]
            i += 8
        elif wire == 2:
            n, i = _varint(buf, i)
            out[num] = buf[i:i + n]
            i += n
        elif wire == 5:
            out[num] = struct.unpack_from("<f", buf, i)[0]
            i += 4
        else:
            raise ValueError(f"wire type {wire}")
    return out


def decode_frame_transform(buf: bytes) -> dict:
    """foxglove.FrameTransform: 1 timestamp, 2 parent_frame_id, 3 child_frame_id, 4 translation, 5 rotation."""
    f = _fields(buf)
    tr, rot = _fields(f.get(4, b"")), _fields(f.get(5, b""))
    return {"parent": f.get(2, b"").decode(), "child": f.get(3, b"").decode(),
            "translation": [tr.get(k, 0.0) for k in (1, 2, 3)], "rotation": [rot.get(k, 0.0) for k in (1, 2, 3, 4)]}


async def run(url: str, out: Path, ready: Path, stop: Path, seconds: float) -> None:
    channels, subs, messages, info, others, retries = {}, {}, {}, None, [], {}
    deadline = time.monotonic() + seconds
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None, open_timeout=10) as ws:
        chosen = ws.subprotocol
        ready.write_text("connected\n")
        while time.monotonic() < deadline and not stop.exists():
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.2)
            except asyncio.TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "serverInfo":
                    info = msg
                elif msg.get("op") == "status" and str(msg.get("message", "")).startswith("Unknown channel ID: "):
                    # the SDK's server can get a subscribe before it has registered the channel it just advertised
                    # (a race under load: foxglove/foxglove-sdk#533 is of the same kind); subscribe again, as a
                    # robust client does (bounded: a channel id the server never knows is asked at most 5 times)
                    others.append(msg)
                    cid = int(msg["message"].rsplit(" ", 1)[1])
                    retries[cid] = retries.get(cid, 0) + 1
                    if cid in channels and retries[cid] <= 5:
                        await asyncio.sleep(0.05)
                        sub_id = len(subs) + 1
                        subs[sub_id] = cid
                        again = {"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": cid}]}
                        await ws.send(json.dumps(again))
                elif msg.get("op") == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                        sub_id = len(subs) + 1
                        subs[sub_id] = ch["id"]
                        new.append({"id": sub_id, "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                else:
                    others.append(msg)
                continue
            if frame[0] != 1:  # 1 = message data: op, u32 subscription, u64 log time, payload
                continue
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            ch = channels[subs[sub_id]]
            payload = frame[13:]
            if ch["encoding"] == "json":
                value = json.loads(payload)
            elif ch.get("schemaName") == "foxglove.FrameTransform":
                value = decode_frame_transform(payload)
            else:
                value = {"bytes": len(payload)}
            kept = messages.setdefault(ch["topic"], [])
            if len(kept) < MAX_PER_TOPIC:
                kept.append({"log_time": log_time, "value": value})
    out.write_text(json.dumps({"subprotocol": chosen, "server": info, "channels": list(channels.values()), "messages": messages, "others": others}))


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--url", required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--ready", type=Path, required=True)
    p.add_argument("--stop", type=Path, required=True)
    p.add_argument("--seconds", type=float, default=60.0)
    a = p.parse_args()
    asyncio.run(run(a.url, a.out, a.ready, a.stop, a.seconds))


if __name__ == "__main__":
    main()
