"""The web process: the FastAPI application of a site, and `serve` (uvicorn plus scoring workers of their own).

The web process validates uploads and reads the database; it never scores (workers do, in other processes) and
never imports torch.
"""

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from http import HTTPStatus
from pathlib import Path
from typing import Any

import anyio.to_thread
import httpx
import uvicorn
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from realim import __version__
from realim.leaderboard.api import router as api_router
from realim.leaderboard.config import SiteError
from realim.leaderboard.db import DatabaseBusyError
from realim.leaderboard.intake import Refused
from realim.leaderboard.pages import router as pages_router
from realim.leaderboard.scoring import Scorer
from realim.leaderboard.site import Site
from realim.leaderboard.store import Store
from realim.leaderboard.web import Context

__all__ = [
    "HANDLER_THREADS",
    "Echo",
    "ServeOptions",
    "Spawned",
    "bind",
    "create_app",
    "log_config",
    "serve",
    "spawn",
    "start_workers",
    "stop_workers",
]

Echo = Callable[[str], None]
# Threads for the request handlers: fewer than the database engine's pooled connections (SQLAlchemy's default
# pool: 5 kept + 10 overflow), so a burst of requests waits for a thread, for as long as it takes, instead of a
# thread waiting past the pool's 30 s timeout for a connection (which the client would see as a 500).
HANDLER_THREADS = 14


def create_app(site: Site) -> FastAPI:
    """The application serving one site: the JSON API under /api/v1 and the pages."""

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        anyio.to_thread.current_default_thread_limiter().total_tokens = HANDLER_THREADS  # this event loop's pool
        yield
        ctx.db.dispose()

    ctx = Context(site=site, db=site.database(), store=Store(site.store_dir),
                  scorer=Scorer(site.config.dataset, site.secret))  # fmt: skip
    app = FastAPI(
        title=site.config.title,
        version=__version__,
        description="The Real-IM benchmark server: hidden-test submissions, a scoring queue and the boards.",
        openapi_url="/api/v1/openapi.json",
        docs_url="/api/v1/docs",
        redoc_url=None,
        lifespan=lifespan,
    )
    app.state.ctx = ctx

    @app.exception_handler(Refused)
    async def refused(_request: Request, exc: Refused) -> JSONResponse:
        return JSONResponse({"detail": exc.message}, status_code=exc.status)

    @app.exception_handler(DatabaseBusyError)
    async def busy(_request: Request, exc: DatabaseBusyError) -> JSONResponse:  # SQLite locked past the whole wait
        return JSONResponse({"detail": str(exc)}, status_code=HTTPStatus.SERVICE_UNAVAILABLE,
                            headers={"Retry-After": "5"})  # fmt: skip

    @app.exception_handler(RequestValidationError)
    async def invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first.get("loc", ()))
        return JSONResponse({"detail": f"{where}: {first.get('msg', 'invalid')}"},
                            status_code=HTTPStatus.UNPROCESSABLE_ENTITY)  # fmt: skip

    app.include_router(api_router)
    app.include_router(pages_router)
    return app


@dataclass(frozen=True)
class ServeOptions:
    """How `serve` runs.

    Attributes:
        host: interface to bind.
        port: port to bind (0: any free one).
        workers: scoring worker processes started beside the web process.
        poll_s: the workers' wait between looks at an empty queue.
    """

    host: str = "127.0.0.1"
    port: int = 8000
    workers: int = 1
    poll_s: float = 1.0


def start_workers(site_root: Path, count: int, poll_s: float) -> list[subprocess.Popen[bytes]]:
    """Start `count` worker processes (`realim leaderboard worker`), each logging to the site's logs folder."""
    procs = []
    for i in range(count):
        log_file = (site_root / "logs" / f"worker-{i}.log").open("ab")
        cmd = [sys.executable, "-m", "realim", "leaderboard", "worker", str(site_root), "--poll", str(poll_s),
               "--parent", str(os.getpid())]  # fmt: skip
        procs.append(subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT))
        log_file.close()
    return procs


def stop_workers(procs: list[subprocess.Popen[bytes]], timeout_s: float = 10.0) -> None:
    """Ask workers to stop (SIGTERM: they finish writing, never half a result), kill those that do not."""
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def log_config(site: Site, *, console: bool = True) -> dict[str, Any]:
    """uvicorn's logging: the server and access logs into SITE/logs/server.log (and the console).

    Tokens never reach them: they travel in the Authorization header, which uvicorn does not log, and never in
    a URL.
    """
    log_file = str(site.logs_dir / "server.log")
    handlers: dict[str, Any] = {
        "file": {"class": "logging.FileHandler", "formatter": "plain", "filename": log_file, "encoding": "utf-8"}
    }
    if console:
        handlers["console"] = {"class": "logging.StreamHandler", "formatter": "plain", "stream": "ext://sys.stderr"}
    names = list(handlers)
    return {
        "version": 1,
        "disable_existing_loggers": False,
        "formatters": {"plain": {"format": "%(asctime)s %(name)s %(levelname)s %(message)s"}},
        "handlers": handlers,
        "loggers": {name: {"handlers": names, "level": "INFO", "propagate": False}
                    for name in ("uvicorn", "uvicorn.error", "uvicorn.access", "realim.leaderboard")},
    }  # fmt: skip


def bind(host: str, port: int) -> socket.socket:
    """A listening socket on host:port (port 0: a free one; read it back with getsockname)."""
    # proto IPPROTO_TCP, not 0: asyncio sets TCP_NODELAY only on such sockets; without it Nagle's algorithm and
    # delayed ACKs add 40 ms to every keep-alive response
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as err:
        sock.close()
        msg = f"cannot listen on {host}:{port} ({err.strerror}); pick another --port"
        raise SiteError(msg) from err
    sock.listen(128)
    return sock


def serve(site: Site, options: ServeOptions, echo: Echo = print) -> None:
    """Serve a site until interrupted, with its workers beside it.

    Raises:
        SiteError: the address cannot be bound.
    """
    sock = bind(options.host, options.port)
    port = sock.getsockname()[1]
    procs = start_workers(site.root, options.workers, options.poll_s)
    # uvicorn re-raises SIGTERM after its graceful shutdown; with the default action the process would die
    # before `finally` stops the workers
    signal.signal(signal.SIGTERM, lambda _sig, _frame: sys.exit(128 + signal.SIGTERM))
    try:
        config = uvicorn.Config(create_app(site), log_config=log_config(site), access_log=True)
        server = uvicorn.Server(config)
        echo(f"serving {site.root} at http://{options.host}:{port}/ with {options.workers} worker(s); Ctrl-C stops")
        server.run(sockets=[sock])
    finally:
        stop_workers(procs)
        sock.close()


@dataclass
class Spawned:
    """A site served by `realim leaderboard serve` in a process of its own (tests, benchmarks, local trials).

    Attributes:
        process: the web process (its workers are its children).
        url: where it answers, e.g. http://127.0.0.1:41234.
    """

    process: subprocess.Popen[str]
    url: str

    def stop(self, timeout_s: float = 30.0) -> None:
        """Stop it as Ctrl-C would (SIGTERM: it stops its workers first)."""
        self.process.terminate()
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        if self.process.stdout is not None:
            self.process.stdout.close()


def spawn(site_root: Path, *, workers: int = 0, poll_s: float = 1.0, timeout_s: float = 60.0,
          env: dict[str, str] | None = None) -> Spawned:  # fmt: skip
    """Start `realim leaderboard serve SITE --port 0` (loopback, a free port) and wait until it answers.

    Raises:
        SiteError: it exited or did not answer within `timeout_s` (the message holds its last output).
    """
    cmd = [sys.executable, "-m", "realim", "leaderboard", "serve", str(site_root), "--host", "127.0.0.1", "--port",
           "0", "--workers", str(workers), "--poll", str(poll_s)]  # fmt: skip
    # its log goes to SITE/logs/server.log; a pipe that nobody reads would block it once full
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    line = proc.stdout.readline() if proc.stdout else ""  # "serving SITE at http://HOST:PORT/ with N worker(s); ..."
    url = line.partition(" at ")[2].partition("/ with")[0]
    deadline = time.monotonic() + timeout_s
    while url and proc.poll() is None and time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/api/v1/status", timeout=5).status_code == HTTPStatus.OK:
                return Spawned(process=proc, url=url)
        except httpx.TransportError:
            time.sleep(0.1)
    Spawned(process=proc, url=url).stop()
    said = line.strip()[-200:] or "no output"
    msg = f"realim leaderboard serve {site_root} did not start ({said}); see {site_root}/logs/server.log"
    raise SiteError(msg)
