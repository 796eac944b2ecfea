"""A Foxglove WebSocket client (subprotocol foxglove.sdk.v1) for `hatn view`: subscribes to
the map and scene channels and counts the messages each brings, then prints them as JSON.

usage: foxglove_ws.py URL MIN_MAP MIN_SCENE TIMEOUT_S
"""

import asyncio
import json
import struct
import sys

import websockets

MAP_TOPIC = "/hatn/map"
SCENE_TOPIC = "/hatn/scene"


async def main():
    url, min_map, min_scene, timeout = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    out = {"map": 0, "scene": 0, "scene_with_agents": 0, "channels": {}, "subprotocol": None}
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        out["subprotocol"] = ws.subprotocol
        subs = {}
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while loop.time() < deadline:
            try:
                msg = await asyncio.wait_for(ws.recv(), max(0.01, deadline - loop.time()))
            except asyncio.TimeoutError:
                break
            if isinstance(msg, str):
                m = json.loads(msg)
                if m.get("op") == "advertise":
                    wanted = []
                    for ch in m["channels"]:
                        out["channels"][ch["topic"]] = {
                            "encoding": ch["encoding"],
                            "schemaName": ch["schemaName"],
                        }
                        if ch["topic"] in (MAP_TOPIC, SCENE_TOPIC) and ch["topic"] not in subs.values():
                            sid = len(subs) + 1
                            subs[sid] = ch["topic"]
                            wanted.append({"id": sid, "channelId": ch["id"]})
                    if wanted:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
                continue
            if msg[0] != 1:  # message data
                continue
            sid, _log_time = struct.unpack_from("<IQ", msg, 1)
            payload = msg[13:]
            topic = subs.get(sid)
            if topic == MAP_TOPIC and b"map/lanelets" in payload:
                out["map"] += 1
            elif topic == SCENE_TOPIC:
                out["scene"] += 1
                if b"agent/" in payload:
                    out["scene_with_agents"] += 1
            if out["map"] >= min_map and out["scene_with_agents"] >= min_scene:
                break
    print(json.dumps(out))


asyncio.run(main())
