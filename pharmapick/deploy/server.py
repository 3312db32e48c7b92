"""``pharmapick-serve --pack DIR | --checkpoint PATH | --export DIR --port N``: the grasp planner over HTTP.

FastAPI on uvicorn, one process, one planner; requests are planned one at a time (the planner is not thread-safe;
concurrent requests queue on a lock, none fails).

* ``GET /health`` -> ``{"status": "ok", "model": {...}, "manifest": {...}}``: what the planner is (algorithm, networks,
  detector, catalogue, image size, runtime, device) and the pack's ``policy.json`` (without its config) or the
  export's ``manifest.json`` (file hashes, versions).
* ``POST /plan``, multipart form: files ``rgb`` (PNG/JPEG, or ``.npy`` uint8 [H, W, 3]) and ``depth`` (16-bit PNG in
  ``depth_scale`` units, or ``.npy`` float32 metres), fields ``camera`` (the camera JSON of
  :mod:`pharmapick.deploy.frames`), ``drug`` (a catalogue name), optional ``top_k`` (default 5) -> the JSON of
  :meth:`~pharmapick.deploy.GraspPlanner.plan`. Coded stock (a policy trained on ``catalogue=generated``) adds the
  file ``hires`` (the full-resolution sensor: PNG or ``.npy`` uint8 [s*H, s*W, 3]) and the fields ``scale`` (s;
  default: the camera JSON's ``hires_scale``, else the hires image's size over the picture's), ``manifest`` (the
  tote's manifest JSON, ``{"today": ..., "skus": [...]}`` or the list of SKUs; default: the policy's catalogue) and
  ``today`` (YYYY-MM-DD; default: the manifest's); the drug is then a manifest name or GTIN.

Bad requests are answered with a one-line ``{"detail": ...}`` and the server keeps serving: a missing part or an
unreadable image 422, wrong shapes, non-finite or negative depth, an unknown drug 422, coded fields that are
missing, malformed or sent to a policy of uncoded stock 422, a body over ``--max-body-mb`` (default 64: a 3328 x
3328 sensor PNG is ~15 MB) 413 (refused before it is read where the client says its length, cut off where it does
not).
"""

from __future__ import annotations

import json
import logging
import sys
import threading
from typing import Annotated, Any

from fastapi import FastAPI, File, Form, HTTPException, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from pharmapick.deploy.frames import decode_depth, decode_rgb, parse_camera
from pharmapick.deploy.planner import GraspPlanner

__all__ = ["BodyLimit", "create_app", "main"]

_LOG = logging.getLogger("pharmapick.serve")
DEFAULT_MAX_BODY_MB = 64.0


class BodyLimit:
    """ASGI middleware: a request body over ``max_bytes`` gets 413, by its Content-Length before it is read, else
    as soon as what has streamed in passes the limit (the body is read here, then handed to the app)."""

    def __init__(self, app, max_bytes: int) -> None:
        self.app, self.max_bytes = app, int(max_bytes)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.max_bytes:
            return await self._refuse(send)
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                return None
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            if size > self.max_bytes:
                return await self._refuse(send)
            if not message.get("more_body", False):
                break
        body, sent = b"".join(chunks), False

        async def replay():
            nonlocal sent
            if sent:
                return await receive()
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}

        return await self.app(scope, replay, send)

    async def _refuse(self, send) -> None:
        body = json.dumps({"detail": f"request body over the server's limit of {self.max_bytes} bytes"}).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
            }
        )
        await send({"type": "http.response.body", "body": body})


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())[:400]


def _json_field(text: str, name: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise HTTPException(422, f"{name} is not valid JSON ({err.msg})") from None


def create_app(planner: GraspPlanner, max_body_mb: float = DEFAULT_MAX_BODY_MB):
    """The FastAPI app serving ``planner`` (``/health`` reports it and its pack's or export's info)."""
    app = FastAPI(title="pharmapick grasp planner", version="1")
    lock = threading.Lock()

    @app.exception_handler(RequestValidationError)
    async def _invalid(request, exc: RequestValidationError):  # FastAPI's list of errors -> one line
        parts = []
        for e in exc.errors():
            where = ".".join(str(x) for x in e.get("loc", ()) if x != "body")
            parts.append(f"{where}: {e.get('msg', 'invalid')}")
        return JSONResponse(status_code=422, content={"detail": "; ".join(parts) or "invalid request"})

    @app.exception_handler(Exception)
    async def _failed(request, exc: Exception):  # anything unforeseen: one line, logged whole, the server serves on
        _LOG.exception("plan failed")
        return JSONResponse(
            status_code=500, content={"detail": f"internal error: {type(exc).__name__}: {_one_line(exc)}"}
        )

    @app.get("/health")
    def health() -> dict[str, Any]:
        return {"status": "ok", "model": planner.describe(), "manifest": planner.source.info}

    @app.post("/plan")
    def plan(
        rgb: Annotated[UploadFile, File()],
        depth: Annotated[UploadFile, File()],
        camera: Annotated[str, Form()],
        drug: Annotated[str, Form()],
        top_k: Annotated[int, Form()] = 5,
        hires: Annotated[UploadFile | None, File()] = None,
        scale: Annotated[int | None, Form()] = None,
        manifest: Annotated[str | None, Form()] = None,
        today: Annotated[str | None, Form()] = None,
    ) -> dict[str, Any]:
        cam = _json_field(camera, "camera")
        tote = None if manifest is None else _json_field(manifest, "manifest")
        try:
            K, T, depth_scale, table = parse_camera(cam)
            image = decode_rgb(rgb.file.read(), "rgb")
            depth_m = decode_depth(depth.file.read(), depth_scale, "depth")
            coded: dict[str, Any] = {}
            if hires is not None:
                coded["hires"] = decode_rgb(hires.file.read(), "hires")
                coded["scale"] = scale if scale is not None else cam.get("hires_scale")
            elif scale is not None:
                coded["scale"] = scale
            if tote is not None:
                coded["manifest"] = tote
            if today is not None:
                coded["today"] = today
            with lock:
                result = planner.plan(image, depth_m, K, T, drug, top_k=top_k, table_height=table, **coded)
        except ValueError as err:
            raise HTTPException(422, _one_line(err)) from None
        return result.to_dict()

    return BodyLimit(app, int(max_body_mb * 2**20))


def _load(args) -> GraspPlanner:
    if args.export:
        return GraspPlanner.from_export(args.export)
    if args.checkpoint:
        return GraspPlanner.from_checkpoint(args.checkpoint, device=args.device)
    return GraspPlanner.from_pretrained(args.pack, device=args.device)


def main(argv: list[str] | None = None) -> int:
    """Entry point: a planner that cannot be built is one line on stderr and exit status 2."""
    from pharmapick.training.checkpoint import CheckpointError
    from pharmapick.validation import OneLineParser

    parser = OneLineParser(prog="pharmapick-serve", description=__doc__.split("\n\n")[0])
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--checkpoint", help="a training checkpoint or run directory")
    g.add_argument("--pack", help="a policy pack (default: the shipped one)")
    g.add_argument("--export", help="an export directory (onnxruntime)")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--device", default="cpu", help="cpu, cuda or auto (torch planners)")
    parser.add_argument("--max-body-mb", type=float, default=DEFAULT_MAX_BODY_MB)
    args = parser.parse_or_status(sys.argv[1:] if argv is None else argv)
    if isinstance(args, int):
        return args
    if not 0 <= args.port <= 65535 or not args.max_body_mb > 0:
        print("error: --port must be 0..65535 and --max-body-mb > 0", file=sys.stderr)
        return 2
    try:
        planner = _load(args)
    except (OSError, ValueError, CheckpointError) as err:
        print(f"error: {_one_line(err)}", file=sys.stderr)
        return 2
    import uvicorn

    # uvicorn's own start-up lines are below log_level; one line says where the server listens (Ctrl-C stops it)
    where = f"http://{args.host}:{args.port}"
    print(f"[pharmapick] serving on {where} (POST /plan, GET /health)", file=sys.stderr, flush=True)
    uvicorn.run(create_app(planner, max_body_mb=args.max_body_mb), host=args.host, port=args.port, log_level="warning")
    return 0


if __name__ == "__main__":
    sys.exit(main())
