"""``gazemap ui``: the workbench's web server (FastAPI on uvicorn, 127.0.0.1 only).

Every endpoint is JSON (or an image, a file, a stream of progress events) and is listed,
with its parameters, at ``/openapi.json`` and in docs/workbench.md; the page
(``static/``) is a thin layer over them.  Every request carries the token printed with
the address: in the address (``?token=``, which the page turns into a cookie of this
site only), or in the ``X-Gazemap-Token`` header.  Errors are one line of JSON,
``{"error": "..."}``, never a traceback.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import secrets
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from fastapi import Body, FastAPI, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response, StreamingResponse

from ..errors import GazemapError
from . import results
from .sandbox import OutsideError
from .workbench import MAX_UPLOAD, Workbench

__all__ = ["create_app", "serve"]

STATIC = Path(__file__).parent / "static"
COOKIE = "gazemap_token"
_PAGES = {"/": "index.html", "/app.js": "app.js", "/refpanel.js": "refpanel.js", "/table.js": "table.js",
          "/style.css": "style.css"}


def _error(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": " ".join(str(message).split())}, status_code=status)


def create_app(folders: list[Path], token: str) -> FastAPI:
    """The workbench's web app over ``folders``: the page, its JSON endpoints and the frames,
    every request refused without ``token``."""
    bench = Workbench(folders)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        yield
        bench.close()  # stops background copying; a half-made copy is removed

    app = FastAPI(title="gazemap workbench", docs_url=None, redoc_url=None, lifespan=lifespan)
    app.state.bench = bench

    @app.middleware("http")
    async def guard(request: Request, call_next: Any) -> Response:
        given = (request.query_params.get("token") or request.headers.get("x-gazemap-token")
                 or request.cookies.get(COOKIE))
        if not given or not secrets.compare_digest(given, token):
            return _error(403, "a valid token is required (open the address gazemap ui printed)")
        response = await call_next(request)
        if request.query_params.get("token"):
            response.set_cookie(COOKIE, token, httponly=True, samesite="strict")
        return response

    for kind, status in ((OutsideError, 403), (GazemapError, 400), (KeyError, 404), (IndexError, 404),
                         (FileNotFoundError, 404), (ValueError, 400), (Exception, 500)):
        app.add_exception_handler(kind, _handler(status))
    for route, name in _PAGES.items():
        app.add_api_route(route, _static(name), methods=["GET"], include_in_schema=False)
    app.add_api_route("/favicon.ico", lambda: Response(status_code=204), methods=["GET"],
                      include_in_schema=False)
    _project_routes(app, bench)
    _recording_routes(app, bench)
    _reference_routes(app, bench)
    _result_routes(app, bench)
    return app


def _handler(status: int):
    async def handle(request: Request, exc: Exception) -> JSONResponse:
        if isinstance(exc, GazemapError | OutsideError):
            text = str(exc)
        elif status == 404:
            text = f"not found: {exc.args[0] if exc.args else exc}"
        else:
            text = f"{type(exc).__name__}: {exc}"
        return _error(status, text)
    return handle


def _static(name: str):
    async def page() -> FileResponse:
        return FileResponse(STATIC / name, headers={"Cache-Control": "no-store"})
    return page


def _project_routes(app: FastAPI, bench: Workbench) -> None:
    @app.get("/api/project", summary="The project: recordings, references, AOIs, what was on screen")
    def project() -> dict:
        return {"folder": str(bench.project.folder), **bench.project.data}

    @app.put("/api/project/view", summary="Remember what is on screen (recording, frame)")
    def view(body: dict = Body(...)) -> dict:
        bench.project.set_view({"recording": body.get("recording"), "frame": int(body.get("frame", 0))})
        return {"ok": True}

    @app.get("/api/browse", summary="Folders and files inside the folders opened")
    def browse(path: str = "") -> dict:
        return bench.sandbox.listing(path or None)

    @app.post("/api/recordings", summary="Open a recording folder (any format the readers read), "
              "or a gaze table beside a video: {gaze, video, camera, columns, time_unit, coords, "
              "origin, offset}")
    def add(body: dict = Body(...)) -> dict:
        return bench.add(body)

    @app.delete("/api/recordings/{rid}", summary="Take a recording out of the project")
    def remove(rid: str) -> dict:
        bench.project.remove_recording(rid)
        return {"ok": True}

    @app.get("/api/jobs/{jid}", summary="A mapping job's progress and outcome")
    def job(jid: str) -> dict:
        return bench.jobs.get(jid).view()

    @app.get("/api/jobs/{jid}/events", summary="A job's progress as server-sent events, to its end")
    async def events(jid: str) -> StreamingResponse:
        job = bench.jobs.get(jid)

        async def stream():
            while True:
                view = job.view()
                yield f"data: {json.dumps(view)}\n\n"
                if view["state"] != "running":
                    return
                await asyncio.sleep(0.2)
        return StreamingResponse(stream(), media_type="text/event-stream")

    @app.post("/api/jobs/{jid}/cancel", summary="Cancel a running job (nothing is written)")
    def cancel(jid: str) -> dict:
        bench.jobs.get(jid).cancel.set()
        return {"ok": True}


def _recording_routes(app: FastAPI, bench: Workbench) -> None:
    @app.get("/api/recordings/{rid}/info", summary="gazemap info: summary, problems, frame times")
    def info(rid: str) -> dict:
        return bench.info(rid)

    @app.get("/api/recordings/{rid}/frames/{index}.jpg", summary="Scene frame N, raw or undistorted")
    def frame(rid: str, index: int, undistorted: bool = False) -> Response:
        return Response(bench.frames(rid).jpeg(index, undistorted), media_type="image/jpeg",
                        headers={"Cache-Control": "private, max-age=3600"})

    @app.get("/api/recordings/{rid}/gaze", summary="Gaze samples of frames first..stop-1, raw px")
    def gaze(rid: str, first: int, stop: int) -> list:
        return bench.gaze(rid, first, stop)

    @app.put("/api/recordings/{rid}/settings",
             summary="Settings: occlusion auto or off; a gaze table's clock offset (s)")
    def settings(rid: str, body: dict = Body(...)) -> dict:
        return bench.settings(rid, body)

    @app.post("/api/recordings/{rid}/run", summary="Map the recording in the background: a job")
    def run(rid: str) -> dict:
        return bench.run(rid).view()


def _reference_routes(app: FastAPI, bench: Workbench) -> None:
    @app.post("/api/recordings/{rid}/references",
              summary="Add a reference photo: JSON {path}, or the image itself with ?filename=")
    async def add_reference(rid: str, request: Request, filename: str = "") -> dict:
        if request.headers.get("content-type", "").startswith("application/json"):
            body = await request.json()
            return bench.add_photo(rid, path=str(body.get("path", "")))
        size = int(request.headers.get("content-length") or 0)
        if size > MAX_UPLOAD:
            raise GazemapError(f"the image is larger than {MAX_UPLOAD // 2**20} MiB")
        return bench.add_photo(rid, upload=await request.body(), filename=filename)

    @app.post("/api/recordings/{rid}/keyframe", summary="Take frame N (undistorted) as the keyframe")
    def keyframe(rid: str, body: dict = Body(...)) -> dict:
        return bench.add_keyframe(rid, int(body.get("frame", -1)))

    @app.delete("/api/recordings/{rid}/references/{name}", summary="Remove a reference and its AOIs")
    def remove_reference(rid: str, name: str) -> dict:
        bench.project.remove_reference(rid, name)
        return {"ok": True}

    @app.get("/api/recordings/{rid}/references/{name}.png",
             summary="A reference image (a keyframe undistorted)")
    def reference(rid: str, name: str) -> Response:
        return Response(bench.reference_png(rid, name), media_type="image/png")

    @app.put("/api/recordings/{rid}/aois/{reference}", summary="Set a reference's AOIs (reference px)")
    def set_aois(rid: str, reference: str, body: dict = Body(...)) -> dict:
        bench.set_aois(rid, reference, list(body.get("aois", [])))
        return {"ok": True}

    @app.post("/api/recordings/{rid}/aois/{reference}/copy",
              summary="Copy a reference's AOIs to the same-named reference of other recordings")
    def copy_aois(rid: str, reference: str, body: dict = Body(...)) -> dict:
        return {"copied": bench.copy_aois(rid, reference, list(body.get("to", [])))}


def _result_routes(app: FastAPI, bench: Workbench) -> None:
    out = bench.project.output

    @app.get("/api/recordings/{rid}/result", summary="Counts, cache use, timelines, AOI metrics")
    def summary(rid: str) -> dict:
        return results.summary(_mapped(out(rid)))

    @app.get("/api/recordings/{rid}/overlay/{frame}", summary="Outlines, AOIs and gaze of frame N")
    def overlay(rid: str, frame: int) -> dict:
        return results.overlay(_mapped(out(rid)), frame)

    @app.get("/api/recordings/{rid}/fixations", summary="Fixations, each with its correction")
    def fixations(rid: str) -> list:
        return results.fixations(_mapped(out(rid)))

    @app.put("/api/recordings/{rid}/corrections",
             summary="Correct a fixation: {onset, offset} and reference, x, y | off_reference | "
             "accepted | revert")
    def correct(rid: str, body: dict = Body(...)) -> dict:
        return {"corrections": results.correct(_mapped(out(rid)), body)}

    @app.get("/api/recordings/{rid}/{kind}/{reference}.png",
             summary="A reference's heatmap of the samples (kind heatmap) or scanpath (kind scanpath)")
    def picture(rid: str, kind: str, reference: str) -> Response:
        return Response(results.picture_png(_mapped(out(rid)), reference, kind), media_type="image/png")

    @app.get("/api/recordings/{rid}/report", summary="The HTML report", response_class=HTMLResponse)
    def report(rid: str) -> Response:
        from ..viz import report_html

        result, analysis = results.analysis_of(_mapped(out(rid)))
        return HTMLResponse(report_html(result, analysis))

    @app.get("/api/recordings/{rid}/export/{fmt}.zip", summary="Every table as csv, parquet or eyetrace")
    def export(rid: str, fmt: str) -> Response:
        name = f"{bench.project.recording(rid)['name']}_{fmt}.zip"
        return Response(bench.export_zip(rid, fmt), media_type="application/zip",
                        headers={"Content-Disposition": f'attachment; filename="{name}"'})


def _mapped(folder: Path) -> Path:
    if not (folder / "run.json").is_file():
        raise KeyError("the recording has not been mapped yet")
    return folder


def serve(folders: list[Path], port: int = 0, open_browser: bool = True, token: str | None = None,
          ready: Any = None) -> None:
    """Run the workbench until interrupted; prints (or hands ``ready``) its address."""
    import socket
    import threading
    import webbrowser

    import uvicorn

    token = token or secrets.token_urlsafe(18)
    app = create_app(folders, token)
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", port))
    address = f"http://127.0.0.1:{sock.getsockname()[1]}/?token={token}"
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
    print(f"gazemap workbench: {address}", flush=True)
    if ready is not None:
        ready(address, server)
    if open_browser:
        threading.Timer(0.5, webbrowser.open, args=(address,)).start()
    try:
        server.run(sockets=[sock])
    finally:
        sock.close()
