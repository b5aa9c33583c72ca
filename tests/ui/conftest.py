from __future__ import annotations

import json
import shutil
import threading
import urllib.error
import urllib.request
from pathlib import Path

import pandas as pd
import pytest

from gazemap.ui.server import serve


class Client:
    """Requests to a running workbench, over loopback."""

    def __init__(self, base: str, token: str):
        self.base, self.token = base, token

    def call(self, method: str, path: str, body=None, token: bool = True, raw: bytes | None = None,
             content_type: str = "application/json"):
        sep = "&" if "?" in path else "?"
        url = self.base + path + (f"{sep}token={self.token}" if token else "")
        data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
        req = urllib.request.Request(url, data=data, method=method,
                                     headers={"Content-Type": content_type} if data is not None else {})
        try:
            with urllib.request.urlopen(req, timeout=120) as r:
                payload = r.read()
                kind = r.headers.get("content-type", "")
                return r.status, (json.loads(payload) if "json" in kind else payload)
        except urllib.error.HTTPError as e:
            with e:
                return e.code, json.loads(e.read())

    def get(self, path, **kw):
        return self.call("GET", path, **kw)

    def post(self, path, body=None, **kw):
        return self.call("POST", path, body if body is not None else {}, **kw)

    def put(self, path, body, **kw):
        return self.call("PUT", path, body, **kw)


def start(folders: list[Path], token: str = "test-token"):
    ready = threading.Event()
    held = {}

    def on_ready(address, server):
        held["address"], held["server"] = address, server
        ready.set()

    thread = threading.Thread(target=serve, args=(folders, 0, False, token, on_ready), daemon=True)
    thread.start()
    assert ready.wait(30)
    server = held["server"]
    while not server.started:
        threading.Event().wait(0.05)
    base = held["address"].split("/?")[0]
    return base, server, thread


def table_on_its_own_clock(project, small, shift_s: float):
    """``small``'s gaze as a tab-separated table in milliseconds on a clock ``shift_s``
    ahead of the video's, beside a copy of its video."""
    from gazemap import open_recording

    native = open_recording(small)
    g = native.gaze
    t_ms = (g.timestamps - native.frame_times[0] + shift_s) * 1000
    folder = project / "table"
    folder.mkdir()
    pd.DataFrame({"t": t_ms, "gx": g.xy[:, 0], "gy": g.xy[:, 1], "q": g.confidence}).to_csv(
        folder / "p01_gaze.tsv", sep="\t", index=False, float_format="%.6f")
    (folder / "world.mp4").write_bytes((small / "scene.mp4").read_bytes())
    return native, folder


@pytest.fixture()
def project(small, tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("GAZEMAP_CACHE_DIR", str(tmp_path / "cache"))  # no entries of other runs
    folder = tmp_path / "project"
    shutil.copytree(small, folder / "rec")
    return folder


@pytest.fixture()
def workbench(project):
    base, server, thread = start([project])
    yield Client(base, "test-token"), project
    server.should_exit = True
    thread.join(30)
