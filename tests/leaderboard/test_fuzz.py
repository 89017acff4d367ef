"""Fuzzing the live server's API from its own OpenAPI document (schemathesis): no 5xx, and every answer (status,
media type, body) is one the document declares, for an anonymous caller, a participant and an admin.

Schemathesis' pytest loader `from_fixture` cannot run under pytest 9 (it sets the private `Function._nodeid`);
the test therefore loads the document with `schemathesis.openapi.from_url` from the live server and drives each
operation's hypothesis strategy itself, with bounded examples and no shrinking, so the whole run stays short.
"""

from collections.abc import Callable
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.errors import Unsatisfiable
from live_site import Live
from schemathesis import Case
from schemathesis.core.result import Ok
from schemathesis.generation import GenerationMode
from test_submissions import _new_team

EXAMPLES = 6  # per operation, caller and mode: every route is reached, and the run stays in seconds
WHO = ("anonymous", "participant", "admin")


def _token(live: Live, who: str) -> str | None:
    if who == "participant":  # a team of its own: fuzzed DELETEs cannot cancel another test's submissions
        return _new_team(live, f"fuzzer {live.url[-5:]}")
    return live.admin if who == "admin" else None


def _fuzz(operation: schemathesis.APIOperation[Any, Any, Any, Any], mode: GenerationMode,
          call: Callable[[Case[Any]], object]) -> None:  # fmt: skip
    @given(case=operation.as_strategy(generation_mode=mode))
    @settings(max_examples=EXAMPLES, deadline=None, database=None, phases=[Phase.explicit, Phase.generate],
              suppress_health_check=list(HealthCheck))  # fmt: skip
    def run(case: Case[Any]) -> None:
        call(case)

    run()


# The document and the routes are the same on both databases, whose behaviour the other server tests cover; fuzzing
# once keeps the suite's time (6 examples x 2 kinds x every operation, per caller).
@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
@pytest.mark.parametrize("who", WHO)
def test_every_operation_answers_as_its_openapi_document_declares(live: Live, who: str) -> None:
    schema = schemathesis.openapi.from_url(f"{live.url}/api/v1/openapi.json")
    token = _token(live, who)
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    operations = [result.ok() for result in schema.get_all_operations() if isinstance(result, Ok)]
    assert len(operations) >= 14  # every route of docs/leaderboard.md's table
    failures = []
    for op in operations:
        if who == "admin" and op.method.upper() != "GET":
            continue  # an admin's writes (hide, rescore, cancel) would change what the other tests see
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            try:
                _fuzz(op, mode, lambda case: case.call_and_validate(headers=headers))
            except Unsatisfiable:
                assert mode is GenerationMode.NEGATIVE  # a route with no parameter to break: nothing to send
            except (Exception, BaseExceptionGroup) as err:  # collect every operation's failure, then report them all
                failures.append(f"{op.method.upper()} {op.path} ({mode.value}): {str(err)[:800]}")
    assert not failures, "\n\n".join(failures)
