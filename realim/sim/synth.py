"""Sim-IM datasets: buildings, actors, walks, skeletons and robots put together into canonical sequences."""

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from tqdm import tqdm

from realim.benchmark.splits import by_sequence, cross_building
from realim.errors import SimError
from realim.format.dataset import dataset_writer
from realim.format.sequence import HumanTrack, PointCloud, PoseSource, RobotTrack, Sequence, SequenceMeta, Style
from realim.io import sha256_file
from realim.raw.rig import RigProfile
from realim.sim.actor import ActorBody, sample_actor
from realim.sim.building import DEFAULT_BUILDINGS, Building, BuildingSpec, make_building, surface_cloud
from realim.sim.bvh import Motion, load_motion, retarget_walk
from realim.sim.floorplan import PlaceKind
from realim.sim.gait import pose_walk
from realim.sim.robot import SIM_IM_RIG, person_in_view, simulate_robot
from realim.sim.walker import StyleCode, Walk, WalkerParams, simulate_walk

__all__ = [
    "EPOCH_START_S",
    "GOAL_KINDS",
    "RIG_NAME",
    "SequencePlan",
    "SynthConfig",
    "actor_pool",
    "building_specs",
    "load_clips",
    "sequence_plans",
    "simulate_sequence",
    "simulated_sequences",
    "synth_canonical",
]

# Real-IM was recorded in 2023; stamps start on a fixed date so that the same seed gives the same bytes.
EPOCH_START_S: Final = 1_700_000_000.0
GOAL_KINDS: Final = (
    PlaceKind.JUNCTION_L,
    PlaceKind.JUNCTION_T,
    PlaceKind.JUNCTION_X,
    PlaceKind.HALL,
    PlaceKind.DEAD_END,
)
RIG_NAME: Final = "sim-im"


@dataclass(frozen=True)
class SynthConfig:
    """What `realim synth canonical` makes (and the walks `realim synth raw` records).

    Attributes:
        buildings: number of buildings; the first five are the defaults ha..he, more are seeded extras.
        sequences_per_building: sequences recorded in each building.
        minutes: length of each sequence, minutes.
        seed: master seed; the same seed gives byte-identical output.
        actors: size of the actor pool (sequences cycle through it, so actors recur across buildings).
        rate_hz: rate of the human and robot truth tracks.
        motion_dir: folder of BVH clips to retarget instead of the procedural gait, or None.
    """

    buildings: int = 5
    sequences_per_building: int = 2
    minutes: float = 4.0
    seed: int = 0
    actors: int = 4
    rate_hz: float = 30.0
    motion_dir: Path | None = None

    def __post_init__(self) -> None:
        if self.buildings < 1 or self.sequences_per_building < 1 or self.actors < 1:
            msg = "synth: --buildings, --sequences and --actors must each be at least 1"
            raise SimError(msg)
        if not 0.1 <= self.minutes <= 120:
            msg = f"synth: --minutes {self.minutes} is outside 0.1..120"
            raise SimError(msg)
        if not 5.0 <= self.rate_hz <= 120.0:
            msg = f"synth: --rate {self.rate_hz} Hz is outside 5..120"
            raise SimError(msg)


@dataclass(frozen=True)
class SequencePlan:
    """One sequence to simulate: its name, building, actor and seed."""

    id: str
    building: int
    number: int
    actor: int
    seed: tuple[int, ...]
    start_s: float


def building_specs(count: int, seed: int) -> list[BuildingSpec]:
    """The default buildings first, then seeded extras coded h6, h7, ..."""
    specs = list(DEFAULT_BUILDINGS[:count])
    for k in range(len(specs), count):
        specs.append(BuildingSpec(code=f"h{k + 1}", seed=seed * 1000 + k, params=DEFAULT_BUILDINGS[k % 5].params))
    return specs


def sequence_plans(config: SynthConfig, specs: list[BuildingSpec]) -> list[SequencePlan]:
    """Real-IM-like names `<building>_f<floor>_seq<n>` with floors cycling 1..4, actors round robin."""
    plans: list[SequencePlan] = []
    for b, spec in enumerate(specs):
        for n in range(config.sequences_per_building):
            k = len(plans)
            plans.append(
                SequencePlan(
                    id=f"{spec.code}_f{1 + b % 4}_seq{n + 1}",
                    building=b,
                    number=n,
                    actor=k % config.actors,
                    seed=(config.seed, b, n),
                    start_s=EPOCH_START_S + 86_400.0 * b + 3_600.0 * n,
                )
            )
    return plans


def actor_pool(config: SynthConfig) -> list[ActorBody]:
    """The actors' bodies, each seeded by (seed, "actor", index) so the pool does not depend on its size."""
    return [sample_actor(np.random.default_rng([config.seed, 0xAC7, i])) for i in range(config.actors)]


def load_clips(motion_dir: Path) -> list[Motion]:
    """Every BVH clip of a folder, in name order.

    Raises:
        SimError: the folder holds no .bvh file.
    """
    paths = sorted(Path(motion_dir).glob("*.bvh"))
    if not paths:
        msg = f"{motion_dir}: no .bvh files to retarget; pass a folder of BVH motion capture"
        raise SimError(msg)
    return [load_motion(p) for p in paths]


def _styles(walk: Walk) -> tuple[str, ...]:
    names = {StyleCode.NORMAL: Style.NORMAL, StyleCode.CRAB: Style.CRAB, StyleCode.VARYING_SPEED: Style.VARYING_SPEED}
    return tuple(names[StyleCode(c)].value for c in np.unique(walk.style))


def simulate_sequence(
    plan: SequencePlan,
    building: Building,
    cloud: PointCloud,
    body: ActorBody,
    config: SynthConfig,
    clips: list[Motion] | None = None,
    *,
    rig: RigProfile = SIM_IM_RIG,
) -> Sequence:
    """Simulate one sequence: a walk through the building, its skeleton, the robot leading the person.

    The sequence records the rig's cameras (`cameras`: intrinsics with distortion, mounts), and its report the
    share of frames the rig's rear camera sees the person.
    """
    rng = np.random.default_rng(list(plan.seed))
    goals = np.array([p.xy_m for p in building.places if p.kind in GOAL_KINDS])
    walk = simulate_walk(
        building.grid, config.minutes * 60.0, rng, params=WalkerParams(), goals_xy_m=goals, rate_hz=config.rate_hz
    )
    joints = retarget_walk(walk, body, clips) if clips else pose_walk(walk, body, rng).joints_map
    robot_rel = simulate_robot(walk, building.grid, rng)
    t = plan.start_s + walk.t_s
    n = t.size
    human = HumanTrack(
        t=t,
        joints_map=joints.astype(np.float32),
        conf=np.ones((n, 18), dtype=np.float32),
        interpolated=np.zeros(n, dtype=bool),
    )
    robot = RobotTrack(
        t=plan.start_s + robot_rel.t,
        T_map_base=robot_rel.T_map_base,
        source=np.full(robot_rel.t.size, PoseSource.TRUTH, dtype=np.uint8),
    )
    in_view = person_in_view(robot_rel, walk, camera=rig.rear, grid=building.grid)
    lead = np.linalg.norm(robot.T_map_base[:, :2, 3] - joints[:, 17, :2], axis=1)
    report = {
        "dropped_frames": {},
        "track_coverage": 1.0,
        "warnings": [],
        "sim": {
            "person_in_rear_view_fraction": round(float(in_view.mean()), 4),
            "robot_lead_m": {
                "median": round(float(np.median(lead)), 3),
                "within_1.5_2.5": round(float(((lead >= 1.5) & (lead <= 2.5)).mean()), 4),
            },
        },
    }
    source = {
        "kind": "sim-im",
        "files": [],
        "simulator": {
            "seed": list(plan.seed),
            "building": building.code,
            "building_seed": building.seed,
            "actor_height_m": round(body.height_m, 4),
            "gait": "bvh-retarget" if clips else "procedural",
            "rate_hz": config.rate_hz,
            "rig_profile": rig.name,
        },
    }
    meta = SequenceMeta(
        id=plan.id,
        building=building.code,
        actor=f"actor{plan.actor + 1:02d}",
        rig=RIG_NAME,
        styles=_styles(walk),
        source=source,
        report=report,
        description=f"Sim-IM truth: {config.minutes:g} min in building {building.code}",
        cameras={"rear": rig.rear.mounted, "front": rig.front.mounted},
    )
    return Sequence(meta=meta, human=human, robot=robot, grid=building.grid, cloud=cloud)


def simulated_sequences(
    config: SynthConfig, clips: list[Motion] | None = None, *, rig: RigProfile = SIM_IM_RIG
) -> Iterator[tuple[SequencePlan, Building, ActorBody, Sequence]]:
    """Every sequence of a configuration, building by building: its plan, building, actor and truth (with the
    cameras of `rig`).

    Each building (and its truth cloud) is made once, when its first sequence is due.
    """
    specs = building_specs(config.buildings, config.seed)
    bodies = actor_pool(config)
    plans = sequence_plans(config, specs)
    for b, spec in enumerate(specs):
        building = make_building(spec.code, spec.seed, params=spec.params)
        cloud = surface_cloud(building, seed=spec.seed)
        for plan in (p for p in plans if p.building == b):
            body = bodies[plan.actor]
            yield plan, building, body, simulate_sequence(plan, building, cloud, body, config, clips, rig=rig)


def synth_canonical(out: Path, config: SynthConfig, *, rig: RigProfile = SIM_IM_RIG, progress: bool = True) -> Path:
    """Write a canonical Sim-IM dataset with its default and cross-building splits.

    The dataset appears at `out` only when complete; Ctrl-C leaves nothing behind. Sequences record the
    cameras of `rig` (default: Sim-IM's, the jiang2024 profile).

    Raises:
        OutputExistsError: `out` exists already.
        SimError: the configuration is impossible (e.g. a motion folder without clips).
    """
    specs = building_specs(config.buildings, config.seed)
    plans = sequence_plans(config, specs)
    clips = load_clips(config.motion_dir) if config.motion_dir else None
    motion_files = (
        [{"name": p.name, "sha256": sha256_file(p)} for p in sorted(config.motion_dir.glob("*.bvh"))]
        if config.motion_dir
        else []
    )
    source = {
        "kind": "sim-im",
        "seed": config.seed,
        "buildings": config.buildings,
        "sequences_per_building": config.sequences_per_building,
        "minutes": config.minutes,
        "actors": config.actors,
        "rate_hz": config.rate_hz,
        "motion_files": motion_files,
    }
    with (
        dataset_writer(out, "sim-im", description="Sim-IM simulated ground truth", source=source) as ds,
        tqdm(total=len(plans), desc="synth", unit="seq", disable=not progress, dynamic_ncols=True) as bar,
    ):
        for _, _, _, seq in simulated_sequences(config, clips, rig=rig):
            ds.add(seq)
            bar.update(1)
        ids = [p.id for p in plans]
        ds.add_split(by_sequence(ids, seed=config.seed))
        if config.buildings >= 2:
            ds.add_split(cross_building({p.id: specs[p.building].code for p in plans}, seed=config.seed))
    return out
