"""``pharmapick-serve --pack DIR | --checkpoint PATH | --export DIR --port N``: the grasp planner over HTTP.

FastAPI on uvicorn, one process, one planner, bound to 127.0.0.1 unless ``--host`` says otherwise.

* ``GET /health`` -> ``{"status": "ok", "model": {...}, "manifest": {...}}``: what the planner is (algorithm, networks,
  detector, catalogue, image size, runtime, device) and the pack's ``policy.json`` (without its config) or the
  export's ``manifest.json`` (file hashes, versions). With ``--token-file``, only ``{"status": "ok"}`` to a request
  without the token.
* ``POST /plan``, multipart form: files ``rgb`` (PNG/JPEG, or ``.npy`` uint8 [H, W, 3]) and ``depth`` (16-bit PNG in
  ``depth_scale`` units, or ``.npy`` float32 metres), fields ``camera`` (the camera JSON of
  :mod:`pharmapick.deploy.frames`), ``drug`` (a catalogue name), optional ``top_k`` (default 5) -> the JSON of
  :meth:`~pharmapick.deploy.GraspPlanner.plan`. Coded stock (a policy trained on ``catalogue=generated``) adds the
  file ``hires`` (the full-resolution sensor: PNG or ``.npy`` uint8 [s*H, s*W, 3]) and the fields ``scale`` (s;
  default: the camera JSON's ``hires_scale``, else the hires image's size over the picture's), ``manifest`` (the
  tote's manifest JSON, ``{"today": ..., "skus": [...]}`` or the list of SKUs; default: the policy's catalogue) and
  ``today`` (YYYY-MM-DD; default: the manifest's); the drug is then a manifest name or GTIN. Any other field: 422.

Limits, each checked before the work it guards (the options of ``main``):

* ``--token-file PATH``: every request but ``GET /health`` needs ``Authorization: Bearer <the file's token>``, else
  401 (``WWW-Authenticate: Bearer``) before its body is read.
* ``--max-concurrency N`` (default 2) requests decode and plan at once (the planner itself one at a time, behind a
  lock: it is not thread-safe); ``--max-queue M`` (default 4) more wait for a slot. A request beyond those is
  answered 503 with ``Retry-After`` at once, its body unread.
* ``--request-timeout-s S`` (default 30) from a request's admission: a body not in by then 408, a request still
  waiting for a slot 503 (``Retry-After``), one whose decoding or plan ends later 504.
* ``--max-body-mb`` (default 64: a 3328 x 3328 sensor PNG is ~15 MB): 413, refused before it is read where the
  client says its length, cut off where it does not.
* ``--max-pixels N``: the most pixels (width x height) of any one image, read from its PNG, JPEG or ``.npy`` header
  before it is decoded; over it 413. Default: 16 x the policy's picture for ``rgb`` and ``depth`` (1024 x 1024
  for 256 x 256) and 256 x it for ``hires`` (4096 x 4096: sensor scales up to 16; the tote's is 13).

Bad requests are answered with a one-line ``{"detail": ...}`` and the server keeps serving: a missing part, an
unknown field, an image whose header does not parse or whose pixels do not decode 422, wrong shapes, non-finite or
negative depth, an unknown drug 422, coded fields that are missing, malformed or sent to a policy of uncoded stock
422.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import sys
import threading
import time
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, FastAPI, File, Form, HTTPException, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from pharmapick.deploy.frames import ImageTooLarge, decode_depth, decode_rgb, parse_camera
from pharmapick.deploy.planner import GraspPlanner

__all__ = ["Admission", "BearerAuth", "BodyLimit", "create_app", "default_max_pixels", "main", "read_token"]

_LOG = logging.getLogger("pharmapick.serve")
DEFAULT_MAX_BODY_MB = 64.0
DEFAULT_MAX_CONCURRENCY = 2
DEFAULT_MAX_QUEUE = 4
DEFAULT_TIMEOUT_S = 30.0
PICTURE_HEADROOM = 16
"""rgb and depth may have this many times the policy's picture's pixels (4x per side; the planner then says the
frame is the wrong size)."""
MAX_HIRES_SCALE = 16
"""hires may have up to this many sensor pixels per picture pixel per side."""
RETRY_AFTER_S = 1
PLAN_FIELDS = ("rgb", "depth", "camera", "drug", "top_k", "hires", "scale", "manifest", "today")
_DEADLINE = "pharmapick.deadline"  # the scope key of a request's deadline (time.monotonic), set on admission


async def _send_json(send, status: int, detail: str, headers: tuple[tuple[bytes, bytes], ...] = ()) -> None:
    """A one-line ``{"detail": ...}`` response straight from ASGI middleware."""
    body = json.dumps({"detail": detail}).encode()
    head = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()), *headers]
    await send({"type": "http.response.start", "status": status, "headers": head})
    await send({"type": "http.response.body", "body": body})


def _is_health(scope) -> bool:
    return scope.get("path") == "/health" and scope.get("method") in ("GET", "HEAD")


class BearerAuth:
    """ASGI middleware: with a ``token``, every request but ``GET /health`` needs ``Authorization: Bearer <token>``
    (compared in constant time), else 401 before anything is read. Without a token it passes everything."""

    def __init__(self, app, token: str | None) -> None:
        self.app, self.token = app, token

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and self.token is not None and not _is_health(scope):
            if not authorized(dict(scope.get("headers") or []).get(b"authorization"), self.token):
                headers = ((b"www-authenticate", b"Bearer"),)
                return await _send_json(send, 401, "missing or wrong bearer token", headers)
        return await self.app(scope, receive, send)


def authorized(header: bytes | None, token: str | None) -> bool:
    """Whether an ``Authorization`` header carries ``token`` (always, without a token)."""
    if token is None:
        return True
    return header is not None and hmac.compare_digest(header, b"Bearer " + token.encode())


class Admission:
    """ASGI middleware: at most ``capacity`` requests (but ``GET /health``) in the server at once, from admission to
    their answer; one more is answered 503 with ``Retry-After`` before its body is read. Each admitted request gets
    its deadline, ``timeout_s`` on, in its scope (read by :class:`BodyLimit` and ``/plan``)."""

    def __init__(self, app, capacity: int, timeout_s: float) -> None:
        self.app, self.capacity, self.timeout_s = app, int(capacity), float(timeout_s)
        self.active = 0

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or _is_health(scope):
            return await self.app(scope, receive, send)
        if self.active >= self.capacity:
            headers = ((b"retry-after", str(RETRY_AFTER_S).encode()),)
            return await _send_json(send, 503, f"server busy ({self.capacity} requests in); retry later", headers)
        self.active += 1
        try:
            return await self.app({**scope, _DEADLINE: time.monotonic() + self.timeout_s}, receive, send)
        finally:
            self.active -= 1


class BodyLimit:
    """ASGI middleware: a request body over ``max_bytes`` gets 413, by its Content-Length before it is read, else
    as soon as what has streamed in passes the limit; one not in by the request's deadline (:class:`Admission`)
    408. The body is read here, then handed to the app."""

    def __init__(self, app, max_bytes: int) -> None:
        self.app, self.max_bytes = app, int(max_bytes)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.max_bytes:
            return await self._refuse(send)
        deadline = scope.get(_DEADLINE)
        chunks: list[bytes] = []
        try:
            async with asyncio.timeout_at(None if deadline is None else _loop_time(deadline)):
                if not await self._read(receive, chunks):
                    return None
        except TimeoutError:
            return await _send_json(send, 408, "request body not received within the server's time limit")
        except _TooLarge:
            return await self._refuse(send)
        body, sent = b"".join(chunks), False
        chunks.clear()

        async def replay():
            nonlocal sent, body
            if sent:
                return await receive()
            sent, whole, body = True, body, b""  # the app holds its copy from here
            return {"type": "http.request", "body": whole, "more_body": False}

        return await self.app(scope, replay, send)

    async def _read(self, receive, chunks: list[bytes]) -> bool:
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                return False
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            if size > self.max_bytes:
                raise _TooLarge
            if not message.get("more_body", False):
                return True

    async def _refuse(self, send) -> None:
        await _send_json(send, 413, f"request body over the server's limit of {self.max_bytes} bytes")


class _TooLarge(Exception):
    pass


def _loop_time(deadline: float) -> float:
    """A ``time.monotonic`` deadline on the running event loop's clock."""
    return asyncio.get_running_loop().time() + (deadline - time.monotonic())


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())[:400]


def _json_field(text: str, name: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise HTTPException(422, f"{name} is not valid JSON ({err.msg})") from None
    except (ValueError, RecursionError) as err:  # an integer of too many digits, nesting too deep
        raise HTTPException(422, f"{name} is not JSON this server reads ({type(err).__name__})") from None


def default_max_pixels(planner: GraspPlanner) -> dict[str, int]:
    """The pixel limit per image part of a planner's requests: :data:`PICTURE_HEADROOM` x its picture for rgb and
    depth, :data:`MAX_HIRES_SCALE` squared x it for hires."""
    h, w = planner.image_size
    picture = PICTURE_HEADROOM * h * w
    return {"rgb": picture, "depth": picture, "hires": MAX_HIRES_SCALE**2 * h * w}


async def _known_fields(request: Request) -> None:
    """422 for a form field ``/plan`` does not take (a misspelt ``top_k`` would pass unseen)."""
    unknown = sorted(set((await request.form()).keys()) - set(PLAN_FIELDS))
    if unknown:
        shown = ", ".join(repr(k[:40]) for k in unknown[:5])
        raise HTTPException(422, f"unknown field(s) {shown}; /plan takes {', '.join(PLAN_FIELDS)}")


def create_app(
    planner: GraspPlanner,
    max_body_mb: float = DEFAULT_MAX_BODY_MB,
    *,
    max_pixels: int | None = None,
    max_concurrency: int = DEFAULT_MAX_CONCURRENCY,
    max_queue: int = DEFAULT_MAX_QUEUE,
    request_timeout_s: float = DEFAULT_TIMEOUT_S,
    token: str | None = None,
):
    """The ASGI app serving ``planner`` with the limits of the module docstring (``max_pixels`` None: the
    defaults of :func:`default_max_pixels`; ``token`` None: no authentication)."""
    app = FastAPI(title="pharmapick grasp planner", version="1")
    lock = threading.Lock()  # the planner is not thread-safe
    slots = threading.BoundedSemaphore(max_concurrency)  # requests decoding or planning
    limits = default_max_pixels(planner) if max_pixels is None else dict.fromkeys(("rgb", "depth", "hires"), max_pixels)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request, exc: RequestValidationError):  # FastAPI's list of errors -> one line
        parts = []
        for e in exc.errors():
            where = ".".join(str(x) for x in e.get("loc", ()) if x != "body")
            parts.append(f"{where}: {e.get('msg', 'invalid')}")
        return JSONResponse(status_code=422, content={"detail": _one_line(Exception("; ".join(parts) or "invalid"))})

    @app.exception_handler(Exception)
    async def _failed(request, exc: Exception):  # anything unforeseen: one line, logged whole, the server serves on
        _LOG.exception("plan failed")
        return JSONResponse(
            status_code=500, content={"detail": f"internal error: {type(exc).__name__}: {_one_line(exc)}"}
        )

    @app.get("/health")
    def health(request: Request) -> dict[str, Any]:
        if not authorized(request.headers.get("authorization", "").encode("latin-1") or None, token):
            return {"status": "ok"}
        return {"status": "ok", "model": planner.describe(), "manifest": planner.source.info}

    def overdue() -> HTTPException:
        return HTTPException(504, f"request over the server's time limit of {request_timeout_s:g} s")

    @app.post("/plan", dependencies=[Depends(_known_fields)])
    def plan(
        request: Request,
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
        deadline = request.scope.get(_DEADLINE, time.monotonic() + request_timeout_s)
        if not slots.acquire(timeout=max(0.0, deadline - time.monotonic())):
            raise HTTPException(
                503,
                f"server busy ({max_concurrency} requests in work) past the time limit; retry later",
                headers={"Retry-After": str(RETRY_AFTER_S)},
            )
        try:
            cam = _json_field(camera, "camera")
            tote = None if manifest is None else _json_field(manifest, "manifest")
            K, T, depth_scale, table = parse_camera(cam)
            image = decode_rgb(rgb.file.read(), "rgb", limits["rgb"])
            depth_m = decode_depth(depth.file.read(), depth_scale, "depth", limits["depth"])
            coded: dict[str, Any] = {}
            if hires is not None:
                coded["hires"] = decode_rgb(hires.file.read(), "hires", limits["hires"])
                coded["scale"] = scale if scale is not None else cam.get("hires_scale")
            elif scale is not None:
                coded["scale"] = scale
            if tote is not None:
                coded["manifest"] = tote
            if today is not None:
                coded["today"] = today
            if not lock.acquire(timeout=max(0.0, deadline - time.monotonic())):
                raise overdue()
            try:
                result = planner.plan(image, depth_m, K, T, drug, top_k=top_k, table_height=table, **coded)
            finally:
                lock.release()
            if time.monotonic() > deadline:
                raise overdue()
        except ImageTooLarge as err:
            raise HTTPException(413, _one_line(err)) from None
        except ValueError as err:
            raise HTTPException(422, _one_line(err)) from None
        finally:
            slots.release()
        return result.to_dict()

    inner = BodyLimit(app, int(max_body_mb * 2**20))
    return BearerAuth(Admission(inner, max_concurrency + max_queue, request_timeout_s), token)


def read_token(path: str | Path) -> str:
    """The bearer token in a file (its first line, stripped); missing, unreadable or empty: a one-line ValueError."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"--token-file {path}: {type(err).__name__}: {_one_line(err)}") from None
    token = (text.splitlines() or [""])[0].strip()
    if not token:
        raise ValueError(f"--token-file {path} is empty")
    if not token.isascii() or not token.isprintable():
        raise ValueError(f"--token-file {path}: the token must be printable ASCII")
    return token


def _load(args) -> GraspPlanner:
    if args.export:
        return GraspPlanner.from_export(args.export)
    if args.checkpoint:
        return GraspPlanner.from_checkpoint(args.checkpoint, device=args.device)
    return GraspPlanner.from_pretrained(args.pack, device=args.device)


def main(argv: list[str] | None = None) -> int:
    """Entry point: bad options, an unreadable token file or a planner that cannot be built are one line on stderr
    and exit status 2."""
    from pharmapick.training.checkpoint import CheckpointError
    from pharmapick.validation import Allowed, OneLineParser, checked

    parser = OneLineParser(prog="pharmapick-serve", description=__doc__.split("\n\n")[0])
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--checkpoint", help="a training checkpoint or run directory")
    g.add_argument("--pack", help="a policy pack (default: the shipped one)")
    g.add_argument("--export", help="an export directory (onnxruntime)")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=checked(int, Allowed(ge=0, le=65535)), default=8000)
    parser.add_argument("--device", default="cpu", help="cpu, cuda or auto (torch planners)")
    parser.add_argument("--max-body-mb", type=checked(float, Allowed(gt=0)), default=DEFAULT_MAX_BODY_MB)
    parser.add_argument(
        "--max-pixels",
        type=checked(int, Allowed(ge=1)),
        default=None,
        help="most pixels of any one image (default: 16 x the picture for rgb and depth, 256 x it for hires)",
    )
    parser.add_argument("--max-concurrency", type=checked(int, Allowed(ge=1)), default=DEFAULT_MAX_CONCURRENCY)
    parser.add_argument("--max-queue", type=checked(int, Allowed(ge=0)), default=DEFAULT_MAX_QUEUE)
    parser.add_argument("--request-timeout-s", type=checked(float, Allowed(gt=0)), default=DEFAULT_TIMEOUT_S)
    parser.add_argument("--token-file", default=None, help="a file holding the bearer token every request needs")
    args = parser.parse_or_status(sys.argv[1:] if argv is None else argv)
    if isinstance(args, int):
        return args
    try:
        token = None if args.token_file is None else read_token(args.token_file)
        planner = _load(args)
    except (OSError, ValueError, CheckpointError) as err:
        print(f"error: {_one_line(err)}", file=sys.stderr)
        return 2
    import uvicorn

    app = create_app(
        planner,
        max_body_mb=args.max_body_mb,
        max_pixels=args.max_pixels,
        max_concurrency=args.max_concurrency,
        max_queue=args.max_queue,
        request_timeout_s=args.request_timeout_s,
        token=token,
    )
    # uvicorn's own start-up lines are below log_level; one line says where the server listens (Ctrl-C stops it)
    where = f"http://{args.host}:{args.port}"
    auth = ", bearer token required" if token else ""
    print(f"[pharmapick] serving on {where} (POST /plan, GET /health{auth})", file=sys.stderr, flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning")
    return 0


if __name__ == "__main__":
    sys.exit(main())
