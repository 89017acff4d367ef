"""The participant's side (httpx): upload a prediction file, wait for its score, list submissions, read boards.

`realim submit`, `realim submissions` and `realim leaderboard show` are thin shells over these functions.
"""

import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import httpx
from tqdm import tqdm

from realim.errors import RealimError

__all__ = [
    "CHUNK",
    "FINAL_STATES",
    "ClientError",
    "Server",
    "board",
    "format_board",
    "rank_of",
    "submission",
    "submissions",
    "upload",
    "wait",
]

CHUNK: Final = 1 << 18
FINAL_STATES: Final = frozenset({"scored", "failed", "error", "cancelled"})


class ClientError(RealimError):
    """The server refused a request, or could not be reached; the message is its one line."""

    def __init__(self, message: str, status: int | None = None) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class Server:
    """A benchmark server and the token to talk to it with (None: anonymous, for public boards)."""

    url: str
    token: str | None = None
    timeout_s: float = 60.0

    def client(self) -> httpx.Client:
        """An HTTP client for the server (the token travels in the Authorization header, never the URL)."""
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        return httpx.Client(base_url=self.url.rstrip("/"), headers=headers, timeout=self.timeout_s)


def _check(response: httpx.Response) -> Any:
    if response.is_success:
        return response.json() if "json" in response.headers.get("content-type", "") else response.text
    try:
        detail = response.json().get("detail", response.text)
    except ValueError:
        detail = response.text.strip()[:300]
    msg = f"server refused ({response.status_code}): {detail}"
    raise ClientError(msg, response.status_code)


def _get(server: Server, path: str, **params: Any) -> Any:
    try:
        with server.client() as client:
            return _check(client.get(path, params=params))
    except httpx.HTTPError as err:
        msg = f"{server.url}: cannot reach the server ({err})"
        raise ClientError(msg) from err


def _chunks(path: Path, bar: "tqdm[Any] | None") -> Iterator[bytes]:
    with path.open("rb") as f:
        while block := f.read(CHUNK):
            if bar is not None:
                bar.update(len(block))
            yield block


def upload(server: Server, phase: str, path: Path, *, progress: bool = True, retries: int = 3) -> dict[str, Any]:
    """Upload a prediction file; a retry after a broken connection reuses the Idempotency-Key (no second copy).

    Returns:
        The server's answer: submission id, quota left, whether it replayed an earlier upload.

    Raises:
        ClientError: the file is missing, the server refused it (its one-line reason), or is unreachable.
    """
    if not path.is_file():
        msg = f"{path}: prediction file is missing"
        raise ClientError(msg)
    size = path.stat().st_size
    headers = {"Idempotency-Key": uuid.uuid4().hex, "Content-Type": "application/octet-stream",
               "Content-Length": str(size)}  # fmt: skip
    for attempt in range(1, retries + 1):
        bar = tqdm(total=size, unit="B", unit_scale=True, desc=f"upload {path.name}", disable=not progress,
                   leave=False)  # fmt: skip
        try:
            with server.client() as client, bar:
                response = client.post(f"/api/v1/phases/{phase}/submissions", content=_chunks(path, bar),
                                       headers=headers)  # fmt: skip
        except httpx.TransportError as err:
            if attempt == retries:
                msg = f"{server.url}: upload failed after {retries} tries ({err})"
                raise ClientError(msg) from err
            time.sleep(min(8.0, 0.5 * 2**attempt))
        else:
            answer: dict[str, Any] = _check(response)
            return answer
    msg = "unreachable"  # the loop returns or raises
    raise AssertionError(msg)


def submission(server: Server, submission_id: int) -> dict[str, Any]:
    """One submission as the server shows it to this token."""
    answer: dict[str, Any] = _get(server, f"/api/v1/submissions/{submission_id}")
    return answer


def wait(server: Server, submission_id: int, *, timeout_s: float = 3600.0, first_s: float = 0.25,
         max_s: float = 10.0, on_state: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """Poll a submission with back-off (x1.5 per poll, at most `max_s` apart) until it is scored or ends.

    Raises:
        ClientError: it is still not done after `timeout_s`.
    """
    deadline = time.monotonic() + timeout_s
    delay, last = first_s, ""
    while True:
        sub = submission(server, submission_id)
        if sub["state"] != last and on_state is not None:
            on_state(sub["state"])
        last = sub["state"]
        if last in FINAL_STATES:
            return sub
        if time.monotonic() > deadline:
            msg = f"submission {submission_id} is still {last} after {timeout_s:.0f} s; check realim submissions later"
            raise ClientError(msg)
        time.sleep(delay)
        delay = min(max_s, delay * 1.5)


def submissions(server: Server) -> dict[str, Any]:
    """The token's team's submissions and remaining quota per phase."""
    answer: dict[str, Any] = _get(server, "/api/v1/submissions")
    return answer


def board(server: Server, phase: str, subset: str = "public", sort: str | None = None) -> dict[str, Any]:
    """A phase's board as JSON."""
    params = {"subset": subset} | ({"sort": sort} if sort else {})
    answer: dict[str, Any] = _get(server, f"/api/v1/phases/{phase}/board", **params)
    return answer


def rank_of(board_json: dict[str, Any], submission_id: int) -> int | None:
    """A submission's rank on a board, or None when it is not on it."""
    return next((r["rank"] for r in board_json["rows"] if r["submission"] == submission_id), None)


def format_board(board_json: dict[str, Any], limit: int = 50) -> str:
    """A board as a text table: rank, method, team, then the path and pose columns (lower is better)."""
    cols = [c for c in board_json["columns"] if c["key"] != "collision_rate"]
    head = f"{'#':>3}  {'method':<24} {'team':<18}" + "".join(f"{_short(c):>12}" for c in cols)
    lines = [f"phase {board_json['phase']}, {board_json['subset']} board, {board_json['protocol']}: errors in mm, "
             f"lower is better, ranked on {board_json['primary_column']}", head, "-" * len(head)]  # fmt: skip
    for r in board_json["rows"][:limit]:
        badge = "" if r["kind"] == "participant" else f" [{r['kind']}]"
        values = "".join(f"{_num(r['values'][c['key']]):>12}" for c in cols)
        lines.append(f"{r['rank']:>3}  {(r['method'] + badge)[:24]:<24} {r['team'][:18]:<18}{values}")
    if len(board_json["rows"]) > limit:
        lines.append(f"... {len(board_json['rows']) - limit} more rows")
    return "\n".join(lines)


def _short(column: dict[str, Any]) -> str:
    group = {"path (mm)": "path ", "pose (mm)": "pose "}.get(column["group"], "")
    return f"{group}{column['label']}".replace(" (mm)", "")


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"
