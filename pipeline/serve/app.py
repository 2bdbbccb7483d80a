"""Serve: the promoted model of one layout over HTTP, for fleet managers (docs/serve.md).

Reads:  layouts/<name>/ (settings; layout.npz and segment.npz are rebuilt from it when missing),
        artifacts/<layout>/promoted/ (watched: a newly promoted model is loaded without a restart)
Writes: every decision to LOG_DIR (default artifacts/<layout>/logs/) serve-*.mcap, rotated (service.DecisionLog)

Endpoints:
  POST /v1/dispatch   one state of DESIGN.md's contract, or a list of them -> for each {task, aisle, tisa,
                      vehicle_cell, confidence, model_sha256, latency_ms} (an object for an object, a list
                      for a list). A bad request is a 422 {"detail": [{"field": "body[2].pending", "message"}]}
                      (a 400 of the same shape, field "body", for a body that cannot be parsed).
  POST /v1/assign     several vehicles at once (free, or driving empty to a pick) and the pending tasks -> one
                      assignment per vehicle and the reassignments, from the fleet planner's matching
                      (serve/assign.py)
  GET  /v1/health     status, the weights' SHA-256, uptime, decisions served, the last reload error
  GET  /v1/model      the promoted model card

`create_app` builds the app (tests drive it with FastAPI's TestClient); `run` is `python -m pipeline serve`.
"""
from __future__ import annotations

import asyncio
import dataclasses
import gc
import threading
import time
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import Body, FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from ..artifacts import paths
from ..artifacts.npz import load_layout, load_regions
from ..artifacts.paths import artifacts_of
from ..artifacts.policy import ensure_derived
from ..config import load_settings
from ..core.attributes import Hierarchy
from ..core.parking import layout_parking
from ..core.policy import StateError, requests_of
from .assign import EXPECTED, assign
from .dispatch import answers, model_decisions
from .errors import excerpt, pydantic_errors, refused
from .service import DecisionLog, ModelWatch

MAX_BATCH = 4096     # states per request: a bigger batch is refused rather than holding the service


class Vehicle(BaseModel):
    model_config = ConfigDict(extra="forbid")
    x: float = Field(strict=True, allow_inf_nan=False, description="metres, map frame")
    y: float = Field(strict=True, allow_inf_nan=False, description="metres, map frame")
    battery: float | None = Field(None, strict=True, ge=0, le=1, description="state of charge, 0-1 (default: "
                                                                             "none, never checked)")


class Pending(BaseModel):
    """A pending task with what the order carries (docs/attributes.md)."""
    model_config = ConfigDict(extra="forbid")
    id: str = Field(description="task id from tasks.yaml")
    priority: int = Field(0, strict=True, ge=-2**31 + 1, le=2**31 - 1, description="class, higher first")
    due_in_s: float | None = Field(None, strict=True, allow_inf_nan=False, description="s until it must be picked")
    dock: str | None = Field(None, description="drop-off dock id of tasks.yaml (default: the nearest)")


class State(BaseModel):
    """One dispatch state (DESIGN.md): the deciding vehicle, the pending tasks (ids, or objects with the
    order's attributes), the other vehicles' assigned pickups."""
    model_config = ConfigDict(extra="forbid")
    vehicle: Vehicle
    pending: list[str | Pending] = Field(description="task ids from tasks.yaml to choose from (at least one), "
                                                     "or {id, priority, due_in_s, dock} objects")
    destinations: list[str] = Field(default_factory=list, description="other vehicles' assigned pickups")


STATES = TypeAdapter(list[State])
# States checked per call of pydantic's validator, which holds the GIL for the whole call: a single request
# beside a 4,096-state batch waits for one slice, not for the batch's whole check.
CHECK_SLICE = 256


def checked(raw: list) -> list[State]:
    """STATES.validate_python, a slice at a time; a slice that fails is checked again as the whole list, so
    that the errors name each state by its index in the body."""
    states = []
    for start in range(0, len(raw), CHECK_SLICE):
        try:
            states += STATES.validate_python(raw[start:start + CHECK_SLICE])
        except ValidationError:
            return STATES.validate_python(raw)
    return states


class ServerTiming:
    """ASGI middleware: each answer carries `Server-Timing: app;dur=<ms>` (W3C Server Timing), the time from
    the request reaching the app to its answer starting, so a client can tell the service's own time from
    its network's and its own queueing (the load test's server-side percentiles)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        t0 = time.perf_counter()

        async def timed(message):
            if message["type"] == "http.response.start":
                dur = f"app;dur={1000 * (time.perf_counter() - t0):.3f}".encode()
                message = {**message, "headers": [*message.get("headers", []), (b"server-timing", dur)]}
            await send(message)
        return await self.app(scope, receive, timed)


class BodyLimits:
    """ASGI middleware: a request body of at most `max_bytes`, all arrived within `seconds` of the request's
    start. A Content-Length over the limit is refused before reading (413); a longer or slower body is
    refused when it crosses the limit, by an HTTPException raised from `receive`, which FastAPI passes on
    to the app's handler (413, or 408 with the connection closed)."""

    def __init__(self, app, max_bytes: int, seconds: float, on_refused):
        self.app, self.max_bytes, self.seconds, self.on_refused = app, max_bytes, seconds, on_refused

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_bytes):
            self.on_refused()
            answer = refused([("body", f"Content-Length {excerpt(length.decode('latin-1'))}; expected at most "
                                       f"{self.max_bytes} bytes (serve.max_body_bytes)")], 413, {"connection": "close"})
            return await answer(scope, receive, send)
        deadline = asyncio.get_running_loop().time() + self.seconds
        got = 0

        async def limited():
            nonlocal got
            left = deadline - asyncio.get_running_loop().time()
            try:
                message = await asyncio.wait_for(receive(), timeout=max(left, 0.001))
            except asyncio.TimeoutError:
                raise StarletteHTTPException(408, f"the body did not arrive within {self.seconds:g} s "
                                                  f"(serve.read_timeout_seconds)") from None
            got += len(message.get("body", b""))
            if got > self.max_bytes:
                raise StarletteHTTPException(413, f"the body is longer than {self.max_bytes} bytes "
                                                  f"(serve.max_body_bytes)")
            return message
        return await self.app(scope, limited, send)


def lifespan(watch: ModelWatch, dlog: DecisionLog, rotate_seconds: float):
    """The service's life: the model watch and a timer that rotates a quiet service's decision log run from
    start-up to shutdown, when the log is closed."""
    @asynccontextmanager
    async def life(app):
        stop = threading.Event()

        def timer():                       # a quiet service still rotates its log
            while not stop.wait(min(1.0, rotate_seconds)):
                dlog.tick()
        thread = threading.Thread(target=timer, name="serve-timer", daemon=True)
        thread.start()
        watch.start()
        # What start-up loaded (the libraries, the layout, the model) lives as long as the service: out of
        # the cyclic collector's scans, whose full passes over it paused a batch for a fifth of its time.
        gc.freeze()
        try:
            yield
        finally:
            stop.set()
            watch.stop()
            thread.join(timeout=5)
            dlog.close()
    return life


def create_app(layout_dir: Path, artifacts_root: Path = Path("artifacts"), log_dir: Path | None = None,
               rotate_decisions: int | None = None, rotate_seconds: float | None = None,
               check_seconds: float | None = None, max_body_bytes: int | None = None,
               read_timeout_seconds: float | None = None) -> FastAPI:
    """The service for one layout: its derived artifacts rebuilt if missing, its promoted model loaded
    (refused at start with a LayoutError when there is none or it does not check out). What is not given
    (None) is the layout's serve settings' (config.Serve)."""
    layout_dir = Path(layout_dir)
    settings = load_settings(layout_dir)
    given = {"rotate_decisions": rotate_decisions, "rotate_seconds": rotate_seconds, "check_seconds": check_seconds,
             "max_body_bytes": max_body_bytes, "read_timeout_seconds": read_timeout_seconds}
    serve = dataclasses.replace(settings.serve, **{k: v for k, v in given.items() if v is not None})
    rotate_decisions, rotate_seconds, check_seconds = serve.rotate_decisions, serve.rotate_seconds, serve.check_seconds
    max_body_bytes, read_timeout_seconds = serve.max_body_bytes, serve.read_timeout_seconds
    art = artifacts_of(layout_dir, artifacts_root)
    ensure_derived(layout_dir, art, settings)
    grid = load_layout(paths.layout_npz(art))
    rule = Hierarchy(grid, settings).warm()   # the chargers' distances before the first request
    parking = layout_parking(grid, load_regions(art), rule.dock_cells)     # POST /v1/assign's parking cells
    watch = ModelWatch(art, grid, paths.promoted_dir(art), check_seconds)
    dlog = DecisionLog(log_dir or paths.logs_dir(art), {"layout_dir": str(layout_dir), "artifacts": str(art),
                                                        "rotate_decisions": rotate_decisions,
                                                        "rotate_seconds": rotate_seconds, **settings.to_dict()},
                       rotate_decisions, rotate_seconds)
    started = time.monotonic()
    counts = Counts()
    app = FastAPI(title="forklift dispatch", version="1", lifespan=lifespan(watch, dlog, rotate_seconds),
                  description="Which pending pickup a free forklift should take (docs/serve.md)")
    app.state.watch, app.state.decision_log, app.state.grid = watch, dlog, grid

    count_refused = counts.refused
    app.add_middleware(BodyLimits, max_bytes=max_body_bytes, seconds=read_timeout_seconds, on_refused=count_refused)
    app.add_middleware(ServerTiming)          # added last: the outermost, so it times the body limits too
    add_error_handlers(app, count_refused)

    @app.post("/v1/dispatch")
    def dispatch(body: Any = Body(..., description="a state object or a list of them")):
        return decide(body, grid, settings.reach, watch, dlog, counts, rule)

    @app.post("/v1/assign")
    def fleet_assign(body: Any = Body(..., description="vehicles, pending, destinations")):
        return assign(body, grid, settings, dlog, counts, parking)

    @app.get("/v1/health")
    def health():
        model = watch.get()
        return {"status": "degraded" if watch.error else "ok", "layout": grid.name,
                "model_sha256": model.card.get("weights", {}), "card_sha256": model.card_sha256,
                "model_loaded_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(model.loaded_at)),
                "model_reloads": watch.reloads, "model_error": watch.error,
                "uptime_s": round(time.monotonic() - started, 3), "decisions_served": counts.decisions,
                "requests_answered": counts.requests, "requests_refused": counts.refusals,
                "decisions_logged": dlog.written, "decision_log": str(dlog.path) if dlog.path else None}

    @app.get("/v1/model")
    def model_card():
        return watch.get().card

    return app


class Counts:
    """What /v1/health reports of the requests: decisions served, requests answered, requests refused (each
    refusal counted once, whichever layer refuses it)."""

    def __init__(self):
        self.decisions = self.requests = self.refusals = 0
        self.lock = threading.Lock()

    def refused(self) -> None:
        with self.lock:
            self.refusals += 1

    def answered(self, decisions: int) -> None:
        with self.lock:
            self.decisions += decisions
            self.requests += 1


def expected_of(request: Request) -> str:
    """What the endpoint asked expects of a body, for a refusal of one that cannot be parsed."""
    return EXPECTED if request.url.path == "/v1/assign" else "a state object or a list of them"


def add_error_handlers(app: FastAPI, count_refused) -> None:
    """Every refusal as one JSON body naming the field (app.refused), counted once; a bug answers 500."""
    @app.exception_handler(RequestValidationError)
    async def bad_body(request: Request, exc: RequestValidationError):
        count_refused()
        return refused(pydantic_errors(exc, (), expected_of(request)))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        if exc.status_code in (408, 413):                          # BodyLimits
            count_refused()
            return refused([("body", exc.detail)], exc.status_code, {"connection": "close"})
        if exc.status_code != 400:                                  # 404, 405: FastAPI's own answer
            return await http_exception_handler(request, exc)
        count_refused()                    # a body FastAPI could not parse (JSON nested too deeply, not UTF-8)
        return refused([("body", f"{exc.detail}; expected {expected_of(request)}")], 400)

    @app.exception_handler(Exception)
    async def unexpected(request: Request, exc: Exception):       # a bug answers 500; the service lives on
        count_refused()
        return refused([("", f"internal error: {type(exc).__name__}: {excerpt(str(exc))}")], 500)


def run(layout_dir: Path, artifacts_root: Path = Path("artifacts"), host: str | None = None, port: int | None = None,
        log_dir: Path | None = None, rotate_decisions: int | None = None, rotate_seconds: float | None = None,
        check_seconds: float | None = None, max_body_bytes: int | None = None,
        read_timeout_seconds: float | None = None) -> None:
    """`python -m pipeline serve`: uvicorn on host:port until interrupted (the open log is closed then); what
    is not given (None) is the layout's serve settings'."""
    import sys

    import torch
    import uvicorn
    # One state per forward pass is fastest on one thread, and requests already run in parallel threads.
    torch.set_num_threads(1)
    app = create_app(layout_dir, artifacts_root, log_dir, rotate_decisions, rotate_seconds, check_seconds,
                     max_body_bytes, read_timeout_seconds)
    serve = load_settings(Path(layout_dir)).serve
    host, port = host if host is not None else serve.host, port if port is not None else serve.port
    print(f"serve {app.state.grid.name}: http://{host}:{port}/v1/dispatch (decision log in "
          f"{app.state.decision_log.logs_dir})", file=sys.stderr, flush=True)
    uvicorn.run(app, host=host, port=port, log_level="warning", access_log=False)


def decide(body, grid, reach: float, watch: ModelWatch, dlog: DecisionLog, counts: Counts, rule: Hierarchy):
    """POST /v1/dispatch: one state or a list of them, checked, decided by the promoted model, logged."""
    if isinstance(body, dict):
        raw, prefix = [body], ("body",)
    elif isinstance(body, list):
        raw, prefix = body, None
    else:
        counts.refused()
        return refused([("body", f"found {type(body).__name__}; expected a state object or a list of them")])
    if not raw or len(raw) > MAX_BATCH:
        counts.refused()
        return refused([("body", f"{len(raw)} states; expected 1 to {MAX_BATCH}")])
    try:
        states = checked(raw)
    except ValidationError as exc:
        counts.refused()
        return refused(pydantic_errors(exc, ("body",)) if prefix is None else
                       [(f.replace("body[0]", "body", 1), m) for f, m in pydantic_errors(exc, ("body",))])
    plain = [s.model_dump(exclude_none=True, exclude_defaults=True) for s in states]
    try:
        req, xy = requests_of(plain, grid, reach)
    except StateError as exc:
        counts.refused()
        where = "body" if prefix is not None else f"body[{exc.index}]"
        return refused([(f"{where}.{exc.field}" if exc.field else where, str(exc))])
    model = watch.get()                # this request decides with this model to its end
    chosen, messages = model_decisions(grid, req, model.policy, xy, "serve", rule)
    dlog.write(messages)
    counts.answered(len(messages))
    out = [{**a, "confidence": m["confidence"], "model_sha256": m["model_sha256"], "latency_ms": m["latency_ms"]}
           for a, m in zip(answers(grid, req, chosen), messages)]
    # Plain JSON already (str, int, finite float): FastAPI's jsonable_encoder would walk it again.
    return JSONResponse(out[0] if prefix is not None else out)
