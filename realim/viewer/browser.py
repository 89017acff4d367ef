"""Headless Chromium driven over the DevTools protocol: load a viewer page, wait until it shows the scene.

For tests and benchmarks; everything stays on 127.0.0.1. Chromium renders WebGL in software here, and about
one run in six hangs, so the browser runs under coreutils `timeout` (which kills its whole process group),
every protocol call has a deadline, and a page is captured repeatedly until it shows what is expected
(a single `--screenshot` run may fire before the scene has arrived, and never fires on viser's playback
pages, whose virtual time does not advance).
"""

import base64
import contextlib
import itertools
import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from websockets.sync.client import connect
from websockets.sync.connection import Connection

from realim.errors import ViewerError

__all__ = ["CHROMIUM", "Page", "chromium", "chromium_available"]

CHROMIUM: Final = "/usr/bin/chromium"
# Switch off everything that would talk to the network or pop up on a first run.
_QUIET_FLAGS: Final = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--disable-extensions",
    "--no-first-run",
    "--no-default-browser-check",
    "--mute-audio",
    "--hide-scrollbars",
)
_DEVTOOLS: Final = re.compile(r"DevTools listening on (ws://\S+)")


def chromium_available(executable: str = CHROMIUM) -> bool:
    """Whether the headless browser and coreutils `timeout` are installed."""
    return Path(executable).is_file() and shutil.which("timeout") is not None


@dataclass
class Page:
    """The browser's tab, driven over the DevTools protocol (`open` replaces it with a fresh one)."""

    connection: Connection
    width: int
    height: int
    call_timeout_s: float
    _target: str | None = None
    _session: str | None = None
    _ids: Iterator[int] = field(default_factory=lambda: itertools.count(1))

    def call(self, method: str, *, browser: bool = False, **params: Any) -> dict[str, Any]:
        """Send a DevTools command to the tab (or the browser) and return its result; events are skipped.

        Raises:
            ViewerError: no answer within the call timeout, or an error answer.
        """
        session = None if browser else self._session
        return _call(self.connection, next(self._ids), method, params, session, self.call_timeout_s)

    def open(self, url: str) -> None:
        """Load a page in a new tab (a tab navigated across sites can lose its DevTools session)."""
        if self._target is not None:
            self.call("Target.closeTarget", browser=True, targetId=self._target)
        self._target = str(self.call("Target.createTarget", browser=True, url=url)["targetId"])
        self._session = str(self.call("Target.attachToTarget", browser=True, targetId=self._target,
                                      flatten=True)["sessionId"])  # fmt: skip
        self.call("Emulation.setDeviceMetricsOverride", width=self.width, height=self.height, deviceScaleFactor=1,
                  mobile=False)  # fmt: skip

    def capture(self, png: Path) -> Path:
        """Save what the tab shows now."""
        png.write_bytes(base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"]))
        return png

    def wait_for(self, png: Path, accept: Callable[[Path], bool], *, timeout_s: float = 60.0,
                 every_s: float = 0.5) -> float:  # fmt: skip
        """Capture the tab until `accept(png)` holds; the seconds it took.

        Raises:
            ViewerError: it never held within `timeout_s` (the last capture is left at `png`).
        """
        t0 = time.perf_counter()
        while True:
            if accept(self.capture(png)):
                return time.perf_counter() - t0
            if time.perf_counter() - t0 > timeout_s:
                msg = f"{png}: the page did not show what was expected within {timeout_s:.0f} s"
                raise ViewerError(msg)
            time.sleep(every_s)


def _call(connection: Connection, call_id: int, method: str, params: dict[str, Any], session: str | None,
          timeout_s: float) -> dict[str, Any]:  # fmt: skip
    message: dict[str, Any] = {"id": call_id, "method": method, "params": params}
    if session is not None:
        message["sessionId"] = session
    connection.send(json.dumps(message))
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        try:
            reply = json.loads(connection.recv(timeout=left))
        except TimeoutError:
            break
        if reply.get("id") == call_id:
            if "error" in reply:
                msg = f"Chromium refused {method}: {reply['error'].get('message', reply['error'])}"
                raise ViewerError(msg)
            return dict(reply.get("result", {}))
    msg = f"Chromium did not answer {method} within {timeout_s:.0f} s (hung)"
    raise ViewerError(msg)


@contextlib.contextmanager
def chromium(*, width: int = 1280, height: int = 800, limit_s: float = 180.0, call_timeout_s: float = 30.0,
             executable: str = CHROMIUM) -> Iterator[Page]:  # fmt: skip
    """A headless Chromium whose tabs are `width` x `height` pixels; killed at exit or after `limit_s`.

    Raises:
        ViewerError: Chromium did not start, or hung.
    """
    with tempfile.TemporaryDirectory(prefix="realim-chromium-") as profile:
        log = Path(profile) / "stderr.log"
        with log.open("w") as err:
            proc = subprocess.Popen(
                ["timeout", "-k", "5", str(limit_s), executable, *_QUIET_FLAGS, f"--user-data-dir={profile}/p",
                 f"--window-size={width},{height}", "--remote-debugging-port=0", "about:blank"],
                stdout=subprocess.DEVNULL, stderr=err, start_new_session=True,
            )  # fmt: skip
        try:
            url = _devtools_url(log, proc, call_timeout_s)
            with connect(url, max_size=None, open_timeout=call_timeout_s) as conn:
                yield Page(conn, width, height, call_timeout_s)
        finally:
            _stop(proc)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    """End the process group of the `timeout` we started (it and the browser): politely, then for sure."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=10)
        if proc.poll() is not None:
            return


def _devtools_url(log: Path, proc: subprocess.Popen[bytes], timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if m := _DEVTOOLS.search(log.read_text(errors="replace")):
            return m[1]
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    msg = f"headless Chromium did not start (exit {proc.poll()}); see its log: {log.read_text()[-300:]!r}"
    raise ViewerError(msg)
