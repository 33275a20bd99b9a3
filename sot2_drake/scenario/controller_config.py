"""Scenario blocks about the controllers: the SMC's gains, the baselines' gains and the
fuzzy compensator's parameters (Section 3 of the paper)."""

import dataclasses
from dataclasses import dataclass, field

from sot2_drake.core.checks import integer_at_least
from sot2_drake.systems.arm import ArmRecipe
from sot2_drake.systems.baselines import nominal_inertias
from sot2_drake.systems.controller_model import ControllerModel


@dataclass
class ControllerModelConfig:
    """What every model-based controller believes about the arm (``smc``, ``t1``, ``t2``,
    ``smc_i``, ``idc``, ``pid``'s gravity compensation, ``adaptive``'s initial estimate).

    A payload or friction on the plant side that is not written here is unknown to them.
    """

    mass_scale: float = 1.0
    """Every body's mass (and rotational inertia) in the model is the true one times this."""
    body_mass_scales: list[float] = field(default_factory=list)
    """One more factor per body (the arm's links in order); empty: 1 for every body."""
    coulomb_friction: list[float] = field(default_factory=list)
    """λ per joint of the model's F(q̇) (N·m); empty: the arm's own Coulomb friction."""
    viscous_friction: list[float] = field(default_factory=list)
    """b per joint (N·m·s/rad) of the model's b q̇; empty: none."""
    friction_smoothing: float = 0.0
    """ε of the model's λ tanh(q̇/ε); 0 means the exact sign."""
    command_delay_periods: int = 0
    """The command delay (control periods) the controllers believe in: a learning
    compensator takes its own command this many periods back as the torque the arm applied.
    The true delay (``disturbances.command_delay_periods``) never reaches a controller."""

    def check(self) -> None:
        """Raises ``ValueError`` naming the key of a value the controllers could not use."""
        integer_at_least("command_delay_periods", self.command_delay_periods, 0)

    def model(self, recipe: ArmRecipe) -> ControllerModel:
        """The :class:`ControllerModel` of the arm made by ``recipe``."""
        return ControllerModel(
            recipe,
            mass_scale=self.mass_scale,
            body_mass_scales=tuple(self.body_mass_scales),
            coulomb_friction=tuple(self.coulomb_friction) if self.coulomb_friction else None,
            viscous_friction=tuple(self.viscous_friction),
            friction_smoothing=self.friction_smoothing,
        )


@dataclass
class SmcConfig:
    """Gains and model of the sliding-mode controller (Section 3.1)."""

    surface_gain: list[float] = field(default_factory=lambda: [5.0])
    """Λ in s = Λe + ė, per joint (1/s)."""
    feedback_gain: list[float] = field(default_factory=lambda: [50.0])
    """P in τ = … + P s, per joint (N·m·s/rad)."""
    feedback_bandwidth: float = 0.0
    """ω (1/s, >= 0); > 0 replaces ``feedback_gain`` by P_i = ω h_ii, h_ii the diagonal of
    the controllers' model mass matrix at q = 0 (:func:`resolve_feedback_gain`): one form for
    any arm. 0 = use ``feedback_gain``."""


def resolve_feedback_gain(smc: SmcConfig, model: ControllerModel) -> SmcConfig:
    """``smc`` with P from ``feedback_bandwidth`` (unchanged when it is 0).

    The rule: with an exact model the SMC gives H ṡ + (C + P)s = 0, so near q = 0 each joint's
    s decays at p_i = P_i/h_ii; P_i = ω h_ii makes that rate ω on every joint of any arm (and
    the matched ``idc``/``pid`` gains, which use the same h_ii, get the pole −ω exactly). h_ii
    is what the controllers believe (``controller_model``, its mass scales included). For the
    discrete SMC keep ω · control_period well below 1 (e.g. ω = 20/s at 1 ms).
    """
    if smc.feedback_bandwidth == 0.0:
        return smc
    plant, context = model.plant_and_context()
    inertias = nominal_inertias(plant, context)
    return dataclasses.replace(
        smc, feedback_gain=(smc.feedback_bandwidth * inertias).tolist(), feedback_bandwidth=0.0
    )


@dataclass
class SmcIConfig:
    """``smc_i``: the SMC plus a discrete integral u = ω, ω += η σ each period (σ = e or s).

    Unset fields follow the fuzzy compensator (``fuzzy:``), so ``smc_i`` is by default the same
    learning law as the network held at one rule: the row that tells what structure adds.
    """

    signal: str | None = None
    """"error" (e, as (38)) or "sliding_surface" (s = Λe + ė); unset: the fuzzy network's."""
    gain: list[float] = field(default_factory=list)
    """η per joint, per control period; empty: the fuzzy network's rate at one rule
    (fuzzy.eta_weight, or μ·P_i with fuzzy.learning_fraction μ)."""
    limit: float | None = None
    """|ω| ≤ limit (N·m); unset: fuzzy.weight_limit."""


@dataclass
class AdaptiveConfig:
    """Slotine–Li adaptive control (the ``adaptive`` baseline, :mod:`sot2_drake.systems.adaptive`).

    Λ and P come from ``smc:`` (the same as the SMC's); θ0 and F̂ from ``controller_model:``.
    θ holds 10 inertial parameters per moving body and one reflected rotor inertia per joint;
    diag Γ = adaptation_gain · (|θ0| + gain_floor · the largest |θ0| of the parameter's kind).
    """

    adaptation_gain: float = 5.0
    """γ >= 0, the adaptation rate relative to each parameter's magnitude (1/(N·m·rad));
    0 = no adaptation (then τ is the SMC's torque)."""
    gain_floor: float = 0.01
    """Γ of a parameter that is 0 in θ0, as a fraction of its kind's largest |θ0| (>= 0)."""
    projection: bool = True
    """Keep θ̂ physical after each update: mass >= mass_fraction · m0, I_xx, I_yy, I_zz >= 0,
    rotor inertia >= 0."""
    mass_fraction: float = 0.1
    """The projection's lower bound on each mass, as a fraction of its initial value (0–1)."""


@dataclass
class IdcConfig:
    """Drake's InverseDynamicsController with integral action (the ``idc`` baseline).

    It commands q̈ = q̈_d + kp e + kd ė + ki ∫e through its own model plant (τ = H q̈ + C q̇ + G),
    so each joint's error obeys e⃛ + kd ë + kp ė + ki e = 0. Empty lists mean the defaults
    matched to the SMC (``smc.surface_gain`` Λ, ``smc.feedback_gain`` P): the SMC with an exact
    model has H ṡ + (C + P)s = 0, s = Λe + ė, i.e. poles −Λ and −p with p = P/h_ii (h_ii the
    model's mass-matrix diagonal at q = 0); the default places the poles at −Λ, −p and a
    slower integral pole −c, c = ½ min(Λ, p): kd = Λ + p + c, kp = Λp + (Λ + p)c, ki = Λpc
    (ki → 0 gives kd = Λ + P/h_ii, kp = ΛP/h_ii exactly). A list of one value broadcasts; a
    gain given alone keeps the others at their matched defaults. The torque is sampled by a
    zero-order hold at ``control_period``, like every other controller.
    """

    kp: list[float] = field(default_factory=list)
    """Position gain per joint (1/s², > 0); empty = matched to the SMC."""
    ki: list[float] = field(default_factory=list)
    """Integral gain per joint (1/s³, >= 0); empty = matched to the SMC."""
    kd: list[float] = field(default_factory=list)
    """Velocity gain per joint (1/s, > 0); empty = matched to the SMC."""
    friction_feedforward: bool = True
    """Add the arm's Coulomb friction λ sgn(q̇) (which the SMC's model has and Drake's IDC
    does not) to the torque; false = Drake's IDC as it comes."""


@dataclass
class PidConfig:
    """Drake's PidController on the state error plus gravity compensation (the ``pid`` baseline).

    τ = Kp e + Kd ė + Ki ∫e + G(q) (+ λ sgn(q̇)), with G(q) from a private model plant; no
    inertia or Coriolis model. Empty lists mean the defaults matched to the SMC: the IDC gains
    of :class:`IdcConfig` times the nominal inertia h_ii (mass-matrix diagonal at q = 0), so
    near q = 0 the decoupled loop h_ii ë + Kd ė + Kp e + Ki ∫e = 0 has the same poles −Λ, −p,
    −c (p = P/h_ii, c = ½ min(Λ, p)): Kd = h_ii(Λ + p + c), Kp = h_ii(Λp + (Λ + p)c),
    Ki = h_ii Λpc (Ki → 0 gives Kd = h_ii Λ + P, Kp = ΛP exactly). A list of one value
    broadcasts; a gain given alone keeps the others at their matched defaults. The torque is
    sampled by a zero-order hold at ``control_period``, like every other controller.
    """

    kp: list[float] = field(default_factory=list)
    """Position gain per joint (N·m/rad, > 0); empty = matched to the SMC."""
    ki: list[float] = field(default_factory=list)
    """Integral gain per joint (N·m/(rad·s), >= 0); empty = matched to the SMC."""
    kd: list[float] = field(default_factory=list)
    """Velocity gain per joint (N·m·s/rad, > 0); empty = matched to the SMC."""
    friction_feedforward: bool = True
    """Add the arm's Coulomb friction λ sgn(q̇) to the torque, as the SMC's model does."""


PERIOD_BANDWIDTH_STEP = 0.05
"""ω · h of :func:`smc_gains_for_period`: the feedback bandwidth per control period."""
PERIOD_SURFACE_STEP = 0.01
"""Λ · h of :func:`smc_gains_for_period`: the sliding surface's rate per control period."""
PERIOD_GAIN_CAP = (10.0, 50.0)
"""The largest (Λ, ω) of :func:`smc_gains_for_period` (1/s): the gains of the real arms'
scenarios at 1 ms, which the rule reaches at h = 1 ms and keeps for faster loops."""


def smc_gains_for_period(control_period: float) -> SmcConfig:
    """The SMC's gains from the control period h alone, in the arm-scaled form
    ``{surface_gain: [Λ], feedback_bandwidth: ω}`` (P_i = ω h_ii, :func:`resolve_feedback_gain`).

    Λ = min(10, 0.01/h) and ω = min(50, 0.05/h) (1/s): at h = 1, 2, 5 ms Λ = 10, 5, 2 and
    ω = 50, 25, 10. With an exact model each joint's s obeys h_ii ṡ = −P_i s near q = 0
    (docs/equations.md, 'The sliding-mode controller'), whose zero-order-hold step multiplies s by
    1 − ω h: ω h ≤ 0.05 keeps that factor within 5 % of 1, far from the discrete limit
    ω h = 2, so a configuration where the true h_ii is several times smaller than at q = 0
    (a folded arm) or a model 30 % wrong is still well inside stability; Λ h ≤ 0.01 (Λ = ω/5)
    keeps the surface's pole −Λ slower than the feedback's −ω. The family of arms of
    ``sot2-drake suite --family`` runs every member with these gains.
    """
    if not (control_period > 0.0):
        raise ValueError(f"control_period must be > 0, got {control_period}")
    surface = min(PERIOD_GAIN_CAP[0], PERIOD_SURFACE_STEP / control_period)
    bandwidth = min(PERIOD_GAIN_CAP[1], PERIOD_BANDWIDTH_STEP / control_period)
    return SmcConfig(surface_gain=[surface], feedback_bandwidth=bandwidth)


DRIVER_MESSAGE_SETS = ("iiwa", "panda")
"""The values of ``driver.messages``: the LCM message sets of :mod:`sot2_drake.deploy`."""


@dataclass
class DriverConfig:
    """What the arm's driver does with each torque command, as a real torque-controlled arm's
    driver does (the iiwa's FRI in torque mode, libfranka on the Panda). The driver is the
    arm's: the controllers know only what this block says of it."""

    compensates_gravity: bool = False
    """The driver adds G(q) of its own model to every command (as the iiwa's cabinet and
    libfranka do): every controller then sends its torque minus its own model's G(q_k)."""
    gravity_mass_scale: float = 1.0
    """The driver's own model: the arm's nominal link masses times this (the true plant may
    differ from it, and from the controllers' ``controller_model``)."""
    torque_rate_limit: list[float] = field(default_factory=list)
    """The fastest torque change the driver accepts (N·m/s per joint, one value for every
    joint; empty: no limit; libfranka: 1000). A command over it stops the run, naming the
    joint, the rate and the time, as the driver would reject it."""
    command_at_next_status: bool = False
    """The driver applies each command at its next status, one period after the status the
    command answers (as a driver answering statuses over LCM does): the deployed loop's own
    delay. In process the arm side adds it to the command path, so that ``sot2-drake run``
    predicts the co-simulated and the deployed loop (where the link itself has it); the
    controllers know it (a learning compensator takes its own command one more period back)."""
    limit_rate: bool = True
    """With ``torque_rate_limit``: the controller limits its command's rate before sending (as
    libfranka's ``franka::limitRate``) and the run reports how many periods it had to
    (``rate_limited_periods``); false: nothing limits it."""
    messages: str = "iiwa"
    """The LCM message set the driver speaks (one of :data:`DRIVER_MESSAGE_SETS`), in the
    co-simulation and for the controller facing a real driver: ``iiwa``
    (``lcmt_iiwa_status`` / ``lcmt_iiwa_command``, torque only, as drake-iiwa-driver; channels
    ``SOT2_ARM_STATUS`` / ``SOT2_ARM_COMMAND``) or ``panda`` (``lcmt_panda_status`` /
    ``lcmt_panda_command`` in torque mode, as drake-franka-driver ``--control_mode=torque``;
    channels ``PANDA_STATUS`` / ``PANDA_COMMAND``). Both carry any joint count. A run in one
    diagram (``sot2-drake run``) has no messages and ignores it."""

    def check(self) -> None:
        """Raises ``ValueError`` for a message set this library does not speak."""
        if self.messages not in DRIVER_MESSAGE_SETS:
            raise ValueError(f"messages: unknown message set {self.messages!r}; expected one "
                             "of " + ", ".join(DRIVER_MESSAGE_SETS))
