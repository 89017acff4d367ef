"""What a phase scores and serves: its scored windows, its public and private halves, its served inputs.

The server's one door to the hidden-test rules of the benchmark layer (realim.benchmark.hidden): a hidden phase
scores and serves only the windows of its protocol's `hidden` rule, so no served history holds (or closely
brackets) a scored future; its set divides, by whole sequence and with the site's secret key, into a public and
a private half. Nothing else in the server decides either.

The follow-ahead board drives the robot through the same windows: every stride-1 window of a phase that is not
hidden, in runs; each served window alone in a hidden phase (realim.followahead.task.served_episodes).
"""

from dataclasses import dataclass
from pathlib import Path

from realim.benchmark.hidden import Half, Halves, export_hidden_inputs, hidden_truth, regenerable_truth, split_halves
from realim.benchmark.inputs import WindowDataset, export_inputs
from realim.benchmark.protocol import Protocol, load_protocol
from realim.benchmark.score import Truth, load_truth
from realim.errors import RealimError
from realim.followahead.task import check_task
from realim.format.dataset import DatasetReader, open_dataset
from realim.leaderboard.config import SiteConfig, SiteError
from realim.leaderboard.models import Phase
from realim.typing import NDArrayStr

__all__ = ["Half", "PhaseSet", "check_phases", "export_phase_inputs", "load_phase_set", "truth_warning"]


@dataclass(frozen=True)
class PhaseSet:
    """The scored set of a phase, loaded once per process.

    Attributes:
        dataset: the dataset holding the truth.
        protocol: the phase's protocol.
        split: the split (name or file) as the phase names it; prediction files must name the same.
        set_name: the scored set.
        hidden: whether only the hidden rule's windows are scored and served.
        truth: the scored windows' truth.
        halves: the public and private halves, or None when the phase has no private half.
    """

    dataset: DatasetReader
    protocol: Protocol
    split: str
    set_name: str
    hidden: bool
    truth: Truth
    halves: Halves | None

    @property
    def window_ids(self) -> NDArrayStr:
        """(W,) the scored window ids every prediction file must hold."""
        return self.truth.index.window_ids()


def load_phase_set(phase: Phase, dataset_path: Path, key: bytes) -> PhaseSet:
    """Load a phase's scored set from the dataset.

    Args:
        phase: the phase.
        dataset_path: the dataset folder.
        key: the site's secret key, salting the halves (with the phase's name, so each phase has its own).

    Raises:
        SiteError: the dataset, split, set or protocol the phase names cannot be loaded, no window is left to
            score, or its follow-ahead board cannot be driven (one line, as the benchmark layer words it).
    """
    try:
        dataset = open_dataset(dataset_path)
        protocol = load_protocol(phase.protocol)
        load = hidden_truth if phase.hidden else load_truth
        truth = load(dataset, phase.split, phase.set_name, protocol)
        seqs = truth.index.sequence_ids
        halves = None
        if phase.private_share > 0 and len(seqs) >= 2:
            halves = split_halves(seqs, key + phase.name.encode(), public_share=1.0 - phase.private_share)
    except RealimError as err:
        msg = f"phase '{phase.name}': {err}"
        raise SiteError(msg) from err
    if len(truth.index) == 0:
        msg = f"phase '{phase.name}': set '{phase.set_name}' of split '{phase.split}' has no windows to score"
        raise SiteError(msg)
    if phase.followahead:
        _check_followahead(phase, dataset, truth, protocol)
    return PhaseSet(dataset=dataset, protocol=protocol, split=phase.split, set_name=phase.set_name,
                    hidden=phase.hidden, truth=truth, halves=halves)  # fmt: skip


def _check_followahead(phase: Phase, dataset: DatasetReader, truth: Truth, protocol: Protocol) -> None:
    """Refuse a follow-ahead board that could not be driven for any file (then no submission would score)."""
    fix = f"set 'followahead: false' for phase '{phase.name}' in site.yaml"
    if not phase.hidden and protocol.stride != 1:
        msg = (f"phase '{phase.name}': its follow-ahead board acts at every frame, but protocol '{protocol.name}' "
               f"has stride {protocol.stride}; {fix}")  # fmt: skip
        raise SiteError(msg)
    try:
        check_task(dataset, truth.index)
    except RealimError as err:
        msg = f"phase '{phase.name}': no follow-ahead board: {err}; {fix}"
        raise SiteError(msg) from err


def export_phase_inputs(phase_set: PhaseSet, out: Path) -> int:
    """Write what a participant downloads for a phase: the `realim windows` export of its scored windows.

    Returns:
        The window count.
    """
    ps = phase_set
    if ps.hidden:
        return export_hidden_inputs(ps.dataset, ps.split, ps.set_name, ps.protocol, out)
    meta = {"name": ps.dataset.name, "version": str(ps.dataset.manifest.get("version", ""))}
    wds = WindowDataset(ps.dataset, ps.split, ps.set_name, ps.protocol)
    return export_inputs(wds, out, dataset_meta=meta, split=ps.split, set_name=ps.set_name)


def truth_warning(phase_set: PhaseSet) -> str | None:
    """Why a hidden phase's truth is not really hidden (simulated from a public seed), or None."""
    return regenerable_truth(phase_set.dataset) if phase_set.hidden else None


def check_phases(config: SiteConfig) -> None:
    """Load every phase of a configuration once, so a site is never made around a phase that cannot be scored
    or that gives another phase's hidden futures away.

    A phase that is not hidden serves every window of its set, and stride-1 histories hold the futures of
    earlier windows: no such phase may cover a sequence that a hidden phase scores.

    Raises:
        SiteError: the first phase that does not load, or a leak between two phases.
    """
    loaded = []
    for p in config.phases:
        phase = Phase(name=p.name, split=p.split, set_name=p.set_name, protocol=p.protocol, hidden=p.hidden,
                      private_share=p.private_share, followahead=p.followahead)  # fmt: skip
        loaded.append((p, set(load_phase_set(phase, config.dataset, b"check").truth.index.sequence_ids)))
    for hidden, scored in ((p, seqs) for p, seqs in loaded if p.hidden):
        for served, seqs in ((p, seqs) for p, seqs in loaded if not p.hidden):
            if shared := sorted(scored & seqs):
                msg = (f"phase '{served.name}' is not hidden, so it serves every window of sequence '{shared[0]}', "
                       f"whose futures the hidden phase '{hidden.name}' scores; make '{served.name}' hidden or give "
                       "it another set")  # fmt: skip
                raise SiteError(msg)
