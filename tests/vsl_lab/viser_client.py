"""A websocket client that speaks viser's wire protocol, as a browser (or an attacker) would."""

from __future__ import annotations

import struct
import threading
import time
from typing import Any

import msgpack
import viser
import zstandard
from websockets.sync.client import connect

from tests.waiting import wait_for

CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0],
          "position": [0.15, -0.55, 0.55], "fov": 1.0, "near": 0.01, "far": 100.0,
          "image_height": 600, "image_width": 800, "look_at": [0.1, 0.1, 0.0],
          "up_direction": [0.0, 0.0, 1.0]}


def decode_viser(frame: bytes) -> list[dict]:
    """One viser websocket frame: [u64 raw size][u64 zstd size][zstd msgpack]…"""
    raw, packed = struct.unpack("<QQ", frame[:16])
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + packed], max_output_size=raw)
    bundle = msgpack.unpackb(inner, raw=False)
    messages = list(bundle["messages"])
    for m in messages:  # when the server sent it, and when it arrived (for latency figures)
        m["_sent_s"], m["_received_s"] = bundle.get("timestampSec"), time.perf_counter()
    return messages


class ViserClient:
    """Connects, reports a camera (viser counts a client as connected from then on), records
    every message it receives, and can type into and click the GUI it was sent."""

    def __init__(self, port: int, path: str = "") -> None:
        """``path``: what follows the host in the websocket's address (``/?vsl_ticket=…``)."""
        self.ws = connect(f"ws://127.0.0.1:{port}{path}",
                          subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
        self.messages: list[dict] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._listen, daemon=True)
        self._thread.start()
        self.send(CAMERA)

    def _listen(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.ws.recv(timeout=0.1)
            except TimeoutError:
                continue
            except Exception:
                return
            data = frame if isinstance(frame, bytes) else frame.encode()
            with self._lock:
                self.messages.extend(decode_viser(data))

    def send(self, message: dict[str, Any]) -> None:
        self.ws.send(msgpack.packb(message))

    def received(self, start: int = 0) -> list[dict]:
        with self._lock:
            return list(self.messages[start:])

    def mark(self) -> int:
        """Where the messages after the replay of the shared scene's state begin."""
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            with self._lock:
                done = [i for i, m in enumerate(self.messages)
                        if m.get("type") == "ReplayDoneMessage"]
                if done:
                    return len(self.messages)
            time.sleep(0.05)
        raise AssertionError("viser never finished replaying the scene's state")

    def after_replay(self) -> list[dict]:
        """Every message since the shared scene's state was replayed to this client."""
        self.mark()
        msgs = self.received()
        start = next(i for i, m in enumerate(msgs) if m.get("type") == "ReplayDoneMessage")
        return msgs[start + 1:]

    def gui(self) -> dict[str, dict]:
        """The GUI elements this client holds now, by label (the latest of each)."""
        out: dict[str, dict] = {}
        removed: set[str] = set()
        for m in self.received():
            if m.get("type") == "GuiRemoveMessage":
                removed.add(m["uuid"])
            elif m.get("type", "").startswith("Gui") and "props" in m and "uuid" in m:
                removed.discard(m["uuid"])
                out[str(m["props"].get("label", m["uuid"]))] = m
        return {k: v for k, v in out.items() if v["uuid"] not in removed}

    def wait_gui(self, label: str, timeout_s: float = 10.0) -> dict:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if label in (found := self.gui()):
                return found[label]
            time.sleep(0.05)
        raise AssertionError(f"no GUI element {label!r}; have {sorted(self.gui())}")

    def set(self, label: str, value: Any) -> None:
        self.send({"type": "GuiUpdateMessage", "uuid": self.wait_gui(label)["uuid"],
                   "updates": {"value": value}})

    def click(self, label: str) -> None:
        self.set(label, True)

    def texts(self, start: int = 0) -> str:
        """Every markdown and label text received (what the person would read)."""
        out = []
        for m in self.received(start):
            for key in ("_markdown", "text"):
                for d in (m, m.get("updates", {}), m.get("props", {})):
                    if isinstance(d, dict) and isinstance(d.get(key), str):
                        out.append(d[key])
        return "\n".join(out)

    def wait_text(self, part: str, timeout_s: float = 10.0) -> str:
        """Every text received, once one holds ``part`` (the controls of a sign-in arrive one
        message at a time: the first of them is no sign the status line is there yet)."""
        return wait_for(lambda: part in (text := self.texts()) and text, timeout_s,
                        f"a text holding {part!r}")

    def sign_in(self, ticket: str) -> None:
        self.set("ticket", ticket)
        self.click("Open")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.ws.close()


def node_updates(messages: list[dict], name: str) -> list[dict]:
    """Messages that move or change the scene node ``name`` (not the ones creating it)."""
    return [m for m in messages if m.get("name") == name
            and m.get("type") in ("SetPositionMessage", "SetOrientationMessage",
                                  "SceneNodeUpdateMessage", "SetSceneNodeVisibilityMessage")]
