"""The hosted submissions: the zero, constant-velocity and Kalman baselines and the reference PathNet+GRU.

Each is forecast on the phase's scored windows, written as an ordinary prediction file and submitted through
the same intake as a participant's upload (validated, stored, queued), as the site's own team and badged. The
reference model needs torch, imported only here and only when it is seeded: the web process never does.
"""

import importlib.util
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select

from realim.benchmark.hidden import restrict_prediction
from realim.benchmark.prediction import Prediction, write_prediction
from realim.leaderboard.admin import hosted_team
from realim.leaderboard.intake import Refused, accept
from realim.leaderboard.models import Kind, Phase
from realim.leaderboard.phaseset import PhaseSet, export_phase_inputs, truth_warning
from realim.leaderboard.scoring import Scorer
from realim.leaderboard.site import Site
from realim.leaderboard.store import Store
from realim.models.baselines import predict_baseline

__all__ = ["BASELINES", "Echo", "Seeded", "ensure_inputs", "seed_site"]

Echo = Callable[[str], None]
BASELINES = ("zero", "cv", "kalman")


@dataclass(frozen=True)
class Seeded:
    """What seeding did for one method of one phase: the submission id, or why there is none."""

    phase: str
    method: str
    submission_id: int | None
    note: str


def _reference(ps: PhaseSet) -> Prediction:
    from realim.models.checkpoint import reference_checkpoint  # torch: only on this path
    from realim.models.predictor import predict_checkpoint

    return predict_checkpoint(reference_checkpoint(), ps.dataset, ps.split, ps.set_name, ps.protocol)


def _forecast(method: str, ps: PhaseSet) -> Prediction:
    """A method's forecast of every window of the phase's set (hidden phases take a subset of them)."""
    if method == "pathnet-gru":
        return _reference(ps)
    return predict_baseline(method, ps.dataset, ps.split, ps.set_name, ps.protocol)


def ensure_inputs(site: Site, phase: Phase, ps: PhaseSet) -> Path:
    """Export the phase's served inputs unless they exist."""
    out = site.inputs_dir / f"{phase.name}.npz"
    if not out.exists():
        export_phase_inputs(ps, out)
    return out


def seed_site(site: Site, *, reference: bool = True, echo: Echo = print) -> list[Seeded]:
    """Export every phase's inputs and submit the hosted baselines (and the reference model) to it.

    Submissions already made are left alone (the intake refuses a file it holds), so seeding twice is harmless.

    Returns:
        One record per phase and method.
    """
    db = site.database()
    store = Store(site.store_dir)
    scorer = Scorer(site.config.dataset, site.secret)
    methods = list(BASELINES)
    if reference and importlib.util.find_spec("torch") is None:
        echo("  reference model skipped: torch is not installed (pip install 'realim[models]')")
    elif reference:
        methods.append("pathnet-gru")
    done: list[Seeded] = []
    forecasts: dict[tuple[str, str, str, str], Prediction] = {}  # phases on the same set share one forecast
    try:
        team = hosted_team(db)
        with db.session() as session:
            phases = list(session.scalars(select(Phase).order_by(Phase.id)))
        for phase in phases:
            ps = scorer.phase_set(phase)
            if warning := truth_warning(ps):
                echo(f"  warning: phase '{phase.name}': {warning}")
            inputs = ensure_inputs(site, phase, ps)
            echo(f"  phase '{phase.name}': {ps.window_ids.size} scored windows, inputs {inputs}")
            for method in methods:
                kind = Kind.REFERENCE if method == "pathnet-gru" else Kind.BASELINE
                with tempfile.TemporaryDirectory(dir=store.incoming) as tmp:
                    path = Path(tmp) / f"{method}.npz"
                    key = (method, ps.split, ps.set_name, ps.protocol.sha256)
                    if key not in forecasts:
                        forecasts[key] = _forecast(method, ps)
                    write_prediction(path, restrict_prediction(forecasts[key], ps.window_ids))
                    try:
                        with store.receive_file(path) as incoming:
                            got = accept(db, store, phase, ps, team.id, incoming, kind=kind)
                        done.append(Seeded(phase.name, method, got.submission_id, "queued"))
                    except Refused as err:
                        done.append(Seeded(phase.name, method, None, err.message))
                echo(f"  {phase.name}: {method} ({kind.value}): {done[-1].note}")
    finally:
        db.dispose()
    return done
