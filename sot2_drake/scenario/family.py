"""A generated family of arms and control periods (``sot2-drake suite --family FILE``).

A family file is a ``family:`` block (:class:`FamilyConfig`, read with Drake's
``yaml_load_typed``, every key checked first) and, beside it, any scenario keys that apply to
every member (``smc:``, ``fuzzy:``, ``logging:`` …; the keys the generator sets are errors).
:func:`family_members` draws from the block's seed, reproducibly, a list of complete
:class:`~sot2_drake.scenario.schema.Scenario` members: random serial arms
(:class:`~sot2_drake.scenario.plant_config.SerialChainConfig`), each with one control period
and one reference kind (the (period, reference) pairs cycle, in an order drawn from the seed, so
each appears equally often), under every condition of the block (an exact model, the
controllers' masses ×0.7 and ×1.3, a tip payload picked up mid-run). Arm ``i`` is drawn from
its own generator, seeded (seed, i), so a family of 8 arms is the first 8 of a family of 24.
Every member runs the SMC with :func:`~sot2_drake.scenario.controller_config.
smc_gains_for_period` (docs/equations.md, 'The sliding-mode controller'). docs/suite.md
describes every rule.
"""


import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load_typed

from sot2_drake.core.checks import ScenarioError
from sot2_drake.scenario.controller_config import ControllerModelConfig, smc_gains_for_period
from sot2_drake.scenario.plant_config import (
    InitialStateConfig,
    MetricsConfig,
    MinimumJerkConfig,
    PayloadConfig,
    PlantUncertaintyConfig,
    ReferenceConfig,
    SerialChainConfig,
    default_simulator_config,
)
from sot2_drake.scenario.schema import (
    Scenario,
    check_duplicate_keys,
    check_keys,
    first_line,
    read_text_file,
    validate_scenario,
    with_text,
    yaml_data,
)

CONDITIONS: dict[str, str] = {
    "exact": "the controllers' model is the arm",
    "mass_under_30": "controller masses ×0.7",
    "mass_over_30": "controller masses ×1.3",
    "payload": "an unknown tip payload picked up mid-run",
}
"""The member conditions a family may list, with what each means."""
MASS_SCALES: dict[str, float] = {"mass_under_30": 0.7, "mass_over_30": 1.3}
"""``controller_model.mass_scale`` of the conditions that set one."""
REFERENCES: dict[str, str] = {"sinusoid": "sin", "minimum_jerk": "mj"}
"""The reference kinds a family may list, with their short names in member names."""
OWNED_KEYS: tuple[str, ...] = (
    "name", "description", "arm", "reference", "initial_state", "control_period", "duration",
    "controller_model", "plant_uncertainty",
)
"""Scenario keys the generator sets on every member: not allowed beside ``family:``."""
GRAVITY = 9.81
ROTOR_PER_EFFORT = (0.001, 0.02)
"""Reflected rotor inertia / the joint's effort limit (s², log-uniform per joint) of an arm
with rotors: a geared actuator's reflected inertia grows with the torque it is sized for
(UR5e's armature 0.1 kg·m² on 150 and 28 N·m joints: 0.0007–0.0036 s²; the Panda's reflected
inertias over its 87 and 12 N·m limits: 0.007–0.017 s²)."""
SINE_AMPLITUDE = (0.3, 0.8)
"""Per-joint amplitude (rad) of a sinusoid, and half the span of minimum-jerk waypoints."""
SINE_FREQUENCY = (0.5, 2.0)
"""Per-joint angular frequency (rad/s) of a sinusoid."""
OFFSET = 0.5
"""|offset| (rad) of a sinusoid, and of the minimum-jerk waypoints' centre, at most."""
MOVE_DURATION = (1.5, 3.0)
"""Minimum-jerk move durations (s)."""
MOVE_DWELL = (0.3, 0.5)
"""Minimum-jerk rests (s) at each waypoint."""
MINIMUM_JERK_PEAK = 10.0 / math.sqrt(3.0)
"""Peak |q̈| of the quintic 10τ³ − 15τ⁴ + 6τ⁵ over a move Δ in T: this × |Δ| / T²."""


@dataclass
class FamilyConfig:
    """``family:``: how many arms, from which seed, and the ranges they are drawn from."""

    arms: int = 24
    """Random arms (>= 1); each gives one member per condition."""
    seed: int = 0
    """Seed (>= 0) of every draw: the same block gives the same members."""
    name: str = ""
    """Prefix of the member names; empty: ``f`` and the seed (``f1_arm03_5dof_2ms_sin_exact``)."""
    periods: list[float] = field(default_factory=lambda: [0.001, 0.002, 0.005])
    """Control periods (s, > 0); each arm gets one."""
    conditions: list[str] = field(default_factory=lambda: list(CONDITIONS))
    """Conditions (exact, mass_under_30, mass_over_30, payload); every arm runs under each."""
    references: list[str] = field(default_factory=lambda: list(REFERENCES))
    """Reference kinds (sinusoid, minimum_jerk); each arm gets one."""
    duration: float = 10.0
    """Simulated time of every member (s)."""
    transient: float = 2.0
    """``metrics.transient`` of every member (s): the RMSE window is t >= transient."""
    joints: list[int] = field(default_factory=lambda: [2, 7])
    """[fewest, most] joints (>= 1), uniform."""
    link_mass: list[float] = field(default_factory=lambda: [0.2, 20.0])
    """[low, high] link mass (kg, > 0), log-uniform."""
    link_length: list[float] = field(default_factory=lambda: [0.1, 0.8])
    """[low, high] link length (m, > 0), uniform; the mass sits at half of it."""
    friction: list[float] = field(default_factory=lambda: [0.0, 0.05])
    """[low, high] Coulomb friction per joint as a fraction of the effort the bare arm needs
    there (``effort_margin`` × its gravity and peak-acceleration torque, no payload), uniform;
    never more than that fraction of the effort limit."""
    payload: list[float] = field(default_factory=lambda: [0.1, 0.5])
    """[low, high] payload of the ``payload`` condition, a fraction of the arm's mass; the
    effort limits carry the high end."""
    payload_time: float = 0.4
    """The payload is picked up at this fraction of ``duration`` (0–1)."""
    effort_margin: float = 3.0
    """Effort limit over the torque the stretched-out arm needs (>= 1; see docs/suite.md)."""
    max_conditioning: float = 10.0
    """A rotor-free arm whose κ (:func:`arm_conditioning`) exceeds this gets its rotors (> 0)."""

    def check(self) -> None:
        """``ValueError`` naming the field."""
        if isinstance(self.arms, bool) or self.arms < 1:
            raise ValueError(f"arms must be an integer >= 1, got {self.arms}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if not self.periods or not all(math.isfinite(p) and p > 0.0 for p in self.periods):
            raise ValueError(f"periods must be a non-empty list of periods > 0 s, got "
                             f"{self.periods}")
        for name, known in (("conditions", CONDITIONS), ("references", REFERENCES)):
            values = getattr(self, name)
            unknown = [value for value in values if value not in known]
            if not values or unknown or len(set(values)) != len(values):
                raise ValueError(f"{name} must list some of {', '.join(known)} once each, got "
                                 f"{values}")
        if not (math.isfinite(self.duration) and self.duration > 0.0):
            raise ValueError(f"duration must be > 0, got {self.duration}")
        if not (0.0 <= self.transient < self.duration):
            raise ValueError(f"transient must be >= 0 and shorter than duration "
                             f"({self.duration} s), got {self.transient}")
        for name, positive in (("joints", True), ("link_mass", True), ("link_length", True),
                               ("friction", False), ("payload", False)):
            values = getattr(self, name)
            if (len(values) != 2 or not all(math.isfinite(v) for v in values)
                    or not (values[0] > 0.0 if positive else values[0] >= 0.0)
                    or values[0] > values[1]):
                raise ValueError(f"{name} must be [low, high] with {'0 <' if positive else '0 <='}"
                                 f" low <= high, got {values}")
        if not (0.0 < self.payload_time < 1.0):
            raise ValueError(f"payload_time must be in (0, 1), got {self.payload_time}")
        if not (self.max_conditioning > 0.0):
            raise ValueError(f"max_conditioning must be > 0, got {self.max_conditioning}")
        if not (self.effort_margin >= 1.0):
            raise ValueError(f"effort_margin must be >= 1, got {self.effort_margin}")

    @property
    def prefix(self) -> str:
        return self.name or f"f{self.seed}"


@dataclass(frozen=True)
class MemberKind:
    """What a member is: its arm, period, reference kind and condition."""

    arm: int
    joints: int
    period: float
    reference: str
    condition: str
    rotors: bool


@dataclass
class FamilyFile:
    """A loaded family file: the block and the YAML of the scenario keys beside it."""

    config: FamilyConfig
    base: str = ""
    """Scenario keys layered on every member (``with_text``), as YAML; empty: none."""
    source: str = ""

    def members(self) -> list[Scenario]:
        return family_members(self.config, self.base, self.source)

    def kinds(self) -> dict[str, MemberKind]:
        return family_kinds(self.config)


def load_family(path: str | Path) -> FamilyFile:
    """Reads and checks a family file; :class:`ScenarioError` naming the problem."""
    return family_from_text(read_text_file(path, "family"), source=str(path))


def family_from_text(text: str, source: str = "") -> FamilyFile:
    """Parses and checks family YAML text (``source`` names it in errors)."""
    label = source or "<family>"
    raw = yaml_data(text, label)
    if not isinstance(raw, dict) or "family" not in raw:
        raise ScenarioError(f"{label}: a family file needs a top-level family: block "
                            "(e.g. family: {arms: 24, seed: 1})")
    check_duplicate_keys(text, label)
    block = raw["family"] if raw["family"] is not None else {}
    check_keys(block, FamilyConfig, "family", label)
    try:
        config = yaml_load_typed(schema=FamilyConfig, data=yaml_dump(block))
        config.check()
    except Exception as error:
        raise ScenarioError(f"{label}: family: {first_line(error)}") from None
    base = {key: value for key, value in raw.items() if key != "family"}
    for key in base:
        if key in OWNED_KEYS:
            raise ScenarioError(f"{label}: {key}: set by the family generator for every "
                                "member (see the family: block's fields); not allowed here")
    if isinstance(base.get("metrics"), dict) and "transient" in base["metrics"]:
        raise ScenarioError(f"{label}: metrics.transient: set by family.transient")
    check_keys(base, Scenario, "", label)
    family = FamilyFile(config, yaml_dump(base) if base else "", source)
    family.members()  # the base layered on every member: a bad value fails here
    return family


# --------------------------------------------------------------------------------------------
# Drawing the members


def _log_uniform(rng: np.random.Generator, bounds: list[float] | tuple[float, float],
                 size: int) -> np.ndarray:
    low, high = math.log(bounds[0]), math.log(bounds[1])
    return np.exp(rng.uniform(low, high, size))


@dataclass(frozen=True)
class _Arm:
    chain: SerialChainConfig
    decreasing: bool
    rotors: bool
    friction_fraction: np.ndarray
    conditioning: float
    rotors_added: bool


def _reach(length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d[i, k]: distance from joint i to link k's mass along the stretched arm (0 for k < i),
    and D[i]: from joint i to the tip."""
    n = length.size
    starts = np.concatenate([[0.0], np.cumsum(length)])
    d = np.zeros((n, n))
    for i in range(n):
        for k in range(i, n):
            d[i, k] = starts[k] - starts[i] + 0.5 * length[k]
    return d, starts[-1] - starts[:-1]


def _draw_reference(rng: np.random.Generator, kind: str, n: int,
                    duration: float) -> tuple[ReferenceConfig | MinimumJerkConfig, float]:
    """The reference of one arm and its peak |q̈_d| over the joints (rad/s²)."""
    amplitude = rng.uniform(*SINE_AMPLITUDE, n)
    if kind == "sinusoid":
        frequency = rng.uniform(*SINE_FREQUENCY, n)
        phase = rng.uniform(0.0, 2.0 * math.pi, n)
        offset = rng.uniform(-OFFSET, OFFSET, n)
        reference = ReferenceConfig(
            amplitude=_rounded(amplitude), angular_frequency=_rounded(frequency),
            phase=_rounded(phase), offset=_rounded(offset))
        return reference, float(np.max(np.array(reference.amplitude)
                                       * np.array(reference.angular_frequency) ** 2))
    centre = rng.uniform(-OFFSET, OFFSET, n)
    points, durations, dwell = [_rounded(centre)], [], []
    elapsed = 0.0
    while elapsed < duration:
        rest = float(rng.uniform(*MOVE_DWELL))
        move = float(rng.uniform(*MOVE_DURATION))
        points.append(_rounded(centre + amplitude * rng.uniform(-1.0, 1.0, n)))
        dwell.append(round(rest, 3))
        durations.append(round(move, 3))
        elapsed += rest + move
    dwell.append(dwell[-1])
    q = np.array(points)
    peak = max(float(np.max(np.abs(q[k + 1] - q[k]))) * MINIMUM_JERK_PEAK / T ** 2
               for k, T in enumerate(durations))
    return MinimumJerkConfig(waypoints=points, durations=durations, dwell=dwell), peak


def _rounded(values: np.ndarray, digits: int = 4) -> list[float]:
    """Short numbers in the members' files (the draw is what is reproducible, not its digits)."""
    return [round(float(value), digits) for value in np.atleast_1d(values)]


def _draw_arm(config: FamilyConfig, rng: np.random.Generator, n: int,
              reference: ReferenceConfig | MinimumJerkConfig, peak_acceleration: float) -> _Arm:
    mass = _log_uniform(rng, config.link_mass, n)
    decreasing = bool(rng.random() < 0.5)
    if decreasing:
        mass = np.sort(mass)[::-1]
    length = rng.uniform(*config.link_length, n)
    horizontal = rng.random(n) < 0.6
    horizontal[0] = False  # the first joint is vertical
    if n > 1 and not horizontal.any():
        horizontal[1] = True  # gravity loads at least one joint
    axes = ["z" if not h else str(rng.choice(["y", "-y"])) for h in horizontal]
    rotors = bool(rng.random() < 0.5)
    per_effort = _log_uniform(rng, ROTOR_PER_EFFORT, n)
    friction_fraction = rng.uniform(*config.friction, n)
    mass, length = np.array(_rounded(mass)), np.array(_rounded(length))
    d, tip = _reach(length)
    payload = config.payload[1] * float(mass.sum())
    hold = GRAVITY * ((d * mass).sum(axis=1) + payload * tip)
    inertia = (d ** 2 * mass).sum(axis=1) + payload * tip ** 2
    # friction scales with what the bare arm needs (a distal joint sized for the payload would
    # otherwise get a friction torque hundreds of times its own link's inertia can carry)
    bare = config.effort_margin * (GRAVITY * (d * mass).sum(axis=1)
                                   + peak_acceleration * (d ** 2 * mass).sum(axis=1))

    def chain(with_rotors: bool) -> SerialChainConfig:
        # effort = margin (hold + a (inertia + rotor)) with rotor = r effort, solved for effort
        r = per_effort if with_rotors else np.zeros(n)
        margin = config.effort_margin
        effort = np.array(_rounded(margin * (hold + peak_acceleration * inertia)
                                   / np.maximum(1.0 - margin * peak_acceleration * r, 0.5), 3))
        return SerialChainConfig(
            num_links=n, mass=mass.tolist(), length=length.tolist(),
            centroid=_rounded(0.5 * length), rotor_inertia=_rounded(r * effort, 5), axes=axes,
            coulomb_friction=_rounded(friction_fraction * bare, 4),
            effort_limit=effort.tolist(), gravity=GRAVITY)

    arm = chain(rotors)
    conditioning = arm_conditioning(arm, reference)
    rotors_added = not rotors and conditioning > config.max_conditioning
    if rotors_added:
        arm, rotors = chain(True), True
        conditioning = arm_conditioning(arm, reference)
    return _Arm(arm, decreasing, rotors, friction_fraction, conditioning, rotors_added)


def arm_conditioning(arm: SerialChainConfig, reference: ReferenceConfig | MinimumJerkConfig,
                     samples: int = 40) -> float:
    """κ = the largest eigenvalue of H(q)⁻¹ diag H(0) over ``samples`` instants of the
    reference: how much faster than ω the SMC's s decays on the arm's fastest mode with
    P = ω diag H(0) (docs/equations.md, 'The sliding-mode controller'); the discrete loop
    needs ω h κ well below 2."""
    n = arm.num_links
    plant, context = ControllerModelConfig().model(arm.recipe(Path.cwd())).plant_and_context()
    plant.SetPositions(context, np.zeros(n))
    diagonal = np.diag(np.diag(plant.CalcMassMatrix(context)))
    system = reference.system(n)
    worst = 0.0
    duration = _reference_span(reference)
    for t in np.linspace(0.0, duration, samples):
        plant.SetPositions(context, np.asarray(system.state_at(float(t))[0]))
        values = np.linalg.eigvals(np.linalg.solve(plant.CalcMassMatrix(context), diagonal))
        worst = max(worst, float(np.max(values.real)))
    return worst


def _reference_span(reference: ReferenceConfig | MinimumJerkConfig) -> float:
    """A span of time that shows the reference's every pose: its moves, or 2π/min ω."""
    if isinstance(reference, MinimumJerkConfig):
        return float(sum(reference.durations) + sum(reference.dwell))
    return 2.0 * math.pi / min(reference.angular_frequency)


def _period_text(period: float) -> str:
    return f"{period * 1000:g}ms".replace(".", "p")


def _combinations(config: FamilyConfig) -> list[tuple[float, str]]:
    """(period, reference kind) of each arm: every pair once per len(pairs) arms, each block in
    an order drawn from the seed."""
    pairs = list(itertools.product(config.periods, config.references))
    chosen: list[tuple[float, str]] = []
    block = 0
    while len(chosen) < config.arms:
        order = np.random.default_rng([config.seed, 1_000_000 + block]).permutation(len(pairs))
        chosen += [pairs[i] for i in order]
        block += 1
    return chosen[: config.arms]


def _describe(arm: _Arm, period: float, reference: str, condition: str, payload: float) -> str:
    chain = arm.chain
    fmt = lambda values: "/".join(f"{v:.3g}" for v in values)  # noqa: E731
    rotor = f"rotors {fmt(chain.rotor_inertia)} kg·m²" if arm.rotors else "no rotor inertia"
    if arm.rotors_added:
        rotor += " (drawn rotor-free, too ill-conditioned without)"
    what = CONDITIONS[condition] + (f" ({payload:.3g} kg)" if condition == "payload" else "")
    return (
        f"{chain.num_links}-joint arm, masses {fmt(chain.mass)} kg"
        f"{' (decreasing)' if arm.decreasing else ''}, lengths {fmt(chain.length)} m, axes "
        f"{','.join(chain.axes)}, {rotor}, Coulomb friction {fmt(chain.coulomb_friction)} N·m "
        f"({fmt(100 * arm.friction_fraction)} % of the bare arm's effort; effort limits "
        f"{fmt(chain.effort_limit)} N·m); "
        f"κ {arm.conditioning:.3g}; period {period * 1000:g} ms; {reference}; {what}."
    )


def _draw(config: FamilyConfig) -> list[tuple[MemberKind, Scenario]]:
    members = []
    for index, (period, kind) in enumerate(_combinations(config)):
        rng = np.random.default_rng([config.seed, index])
        n = int(rng.integers(config.joints[0], config.joints[1] + 1))
        reference, peak = _draw_reference(rng, kind, n, config.duration)
        arm = _draw_arm(config, rng, n, reference, peak)
        payload = round(float(rng.uniform(*config.payload)) * sum(arm.chain.mass), 4)
        simulator = default_simulator_config()  # a fixed step that divides the period
        simulator.max_step_size = period / math.ceil(period / simulator.max_step_size - 1e-9)
        for condition in config.conditions:
            name = (f"{config.prefix}_arm{index:02d}_{n}dof_{_period_text(period)}_"
                    f"{REFERENCES[kind]}_{condition}")
            t_on = round(config.payload_time * config.duration, 6)
            scenario = Scenario(
                name=name,
                description=_describe(arm, period, kind, condition, payload),
                arm=dataclasses.replace(arm.chain),
                reference=dataclasses.replace(reference),
                initial_state=InitialStateConfig(on_reference=True),
                controller="smc",
                control_period=period,
                controller_model=ControllerModelConfig(
                    mass_scale=MASS_SCALES.get(condition, 1.0)),
                smc=smc_gains_for_period(period),
                plant_uncertainty=PlantUncertaintyConfig(payload=PayloadConfig(
                    mass=payload, t_on=t_on) if condition == "payload" else PayloadConfig()),
                duration=config.duration,
                metrics=MetricsConfig(transient=config.transient),
                simulator=simulator,
            )
            members.append((MemberKind(index, n, period, kind, condition, arm.rotors), scenario))
    return members


def family_members(config: FamilyConfig, base: str = "", source: str = "") -> list[Scenario]:
    """Every member of the family, in arm order, each arm's conditions in the block's order:
    complete scenarios, deterministic given ``config`` (its seed). ``base`` (YAML of scenario
    keys) is layered on every member; ``source`` names the family file in errors."""
    members = []
    for _, scenario in _draw(config):
        scenario.source = source
        validate_scenario(scenario)
        if base:
            scenario = with_text(scenario, base, "beside family:")
        members.append(scenario)
    return members


def family_kinds(config: FamilyConfig) -> dict[str, MemberKind]:
    """Member name → :class:`MemberKind` (the same draw as :func:`family_members`)."""
    return {scenario.name: kind for kind, scenario in _draw(config)}


def member_yaml(scenario: Scenario, note: str = "") -> str:
    """A member as a scenario file (``sot2-drake run`` reads it): the keys that differ from the
    schema's defaults, ``note`` as a comment on top."""
    text = yaml_dump_typed(dataclasses.replace(scenario, description="", source=""),
                           defaults=Scenario())
    name, rest = text.split("\n", 1)  # the description unescaped (Drake's dump escapes · ×)
    description = yaml.safe_dump({"description": scenario.description}, allow_unicode=True,
                                 width=96)
    header = "".join(f"# {line}\n" for line in note.splitlines())
    return f"{header}{name}\n{description}{rest}"


def write_members(members: list[Scenario], directory: str | Path, note: str = "") -> list[Path]:
    """Writes each member as ``DIRECTORY/NAME.yaml`` (``note`` as a comment on top); returns
    the paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for scenario in members:
        path = directory / f"{scenario.name}.yaml"
        path.write_text(member_yaml(scenario, note))
        paths.append(path)
    return paths
