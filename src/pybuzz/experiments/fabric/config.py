"""Configuration and results of one emulated flight of the fabric study.

A flight is a pure function of ``(FlightConfig, seed)``:
:func:`pybuzz.experiments.fabric.flight.run_flight` builds everything (the
physics world, the VMs, the station) from these two values only, so flights
can be run in any order, in other processes, or on other machines, and the
same pair always gives the same trajectories.

Weight limit (the study, Sec. IV-A): a Crazyflie weighs 27 g and lifts
42 g, i.e. 15 g of payload on paper (18 g measured), from which 0.1 g is
already used by the motion-capture marker.  :func:`check_payload` refuses a
fabric heavier than the fleet's remaining capacity.
"""
from __future__ import annotations

import math
from typing import Optional
from dataclasses import dataclass, field, replace
import numpy as np

from ...analysis.deviation import Cooperation

__all__ = ["FlightConfig", "FlightResult", "PayloadTooHeavy", "check_payload", "CONDITIONS",
           "CONTROLLERS", "DESIGN_GAIN", "CRAZYFLIE_MASS", "CRAZYFLIE_LIFT", "PAYLOAD_SPEC", "PAYLOAD_MEASURED",
           "MARKER_MASS"]

#: Crazyflie 2.x mass and maximum take-off mass (kg), BitCraze specification
CRAZYFLIE_MASS = 0.027
CRAZYFLIE_LIFT = 0.042
#: payload per Crazyflie (kg): on paper (42 g - 27 g) and as measured in the study
PAYLOAD_SPEC = CRAZYFLIE_LIFT - CRAZYFLIE_MASS
PAYLOAD_MEASURED = 0.018
#: the Optitrack marker every Crazyflie carries (kg)
MARKER_MASS = 0.0001
#: the formation gain (m/s per N) at which the "flown" tuning is designed
DESIGN_GAIN = 30.0

#: controller name -> Buzz script file (in ``buzz_scripts/``); ``none`` flies
#: spring_damper.bzz with the formation term off (``w_form = 0``): constant
#: velocity translation without any control of the distances
CONTROLLERS = {"none": "spring_damper.bzz", "spring_damper": "spring_damper.bzz",
               "lennard_jones": "lennard_jones.bzz"}

#: the study's conditions (row groups of Table I): name -> (controller, fabric)
CONDITIONS = {"No Fabric": ("none", False), "Spring-Damper": ("spring_damper", True),
              "Lennard-Jones": ("lennard_jones", True)}


class PayloadTooHeavy(ValueError):
    """The fabric is heavier than the fleet can lift."""


@dataclass(frozen=True)
class FlightConfig:
    """Everything that defines one flight except the seed (SI units).

    The defaults are the study's protocol: 3 Crazyflies at the corners of an
    equilateral triangle, take-off from slightly elevated platforms to
    0.8 m, then translation along +x at constant velocity, 7 s of it
    analysed.
    """

    #: "none", "spring_damper" or "lennard_jones" (see :data:`CONTROLLERS`)
    controller: str = "spring_damper"
    #: whether the fabric is tied to the Crazyflies
    fabric: bool = True
    n_uavs: int = 3
    #: fabric: mass (kg; the study does not give it: 20 g is 6.7 g per
    #: Crazyflie, well under the 14.9 g it can carry), side of the
    #: equilateral sheet (m), nodes per side, length of the fishing lines (m)
    fabric_mass: float = 0.020
    fabric_side: float = 0.5
    fabric_nodes: int = 7
    line_length: float = 0.05
    #: payload capacity per Crazyflie (kg): PAYLOAD_SPEC (15 g) or PAYLOAD_MEASURED (18 g)
    payload_capacity: float = PAYLOAD_SPEC
    marker_mass: float = MARKER_MASS
    #: formation: circumradius of the triangle (m); spacing = radius * sqrt(3)
    radius: float = 0.2
    #: start: centre of the platforms (x, y), platform height (m), placement
    #: error (m, standard deviation, seeded)
    start_x: float = 0.0
    start_y: float = 0.0
    platform_height: float = 0.3
    placement_noise: float = 0.005
    #: take-off: height (m), duration of the smooth climb and of the hover after it (s)
    takeoff_height: float = 0.8
    takeoff_duration: float = 2.5
    hover_duration: float = 0.5
    #: translation: speed (m/s) along +x; settling time before the analysed
    #: window, window length, and time flown after it (s)
    speed: float = 0.2
    settle: float = 2.0
    window: float = 7.0
    tail: float = 0.5
    #: rates: physics step (s), Buzz control rate (Hz), recording every n physics steps
    physics_dt: float = 0.01
    control_rate: float = 10.0
    record_every: int = 1
    #: communication range of the emulated radio (m)
    comm_range: float = 2.0
    #: the loop that flies it: "groundstation" (pybuzz.groundstation.GroundStation
    #: with emulated Crazyflies behind cflib emu:// links, as on hardware) or
    #: "direct" (the same CommHub + VM loop setting the bodies' setpoints
    #: directly; no cflib needed)
    station: str = "groundstation"
    #: formation tuning: velocity command per newton of formation force
    #: (m/s/N, see tuning.to_script_units) and the estimator's time constant (s).
    #: The "flown" tuning is designed at DESIGN_GAIN: another gain multiplies
    #: the loop gain by gain / DESIGN_GAIN (a gain sweep is a loop-gain sweep).
    gain: float = 30.0
    tau: float = 1.0
    #: how k, B, eps are chosen: "flown" (default: critically damped for the
    #: loop as flown, velocity setpoints through the on-board controller,
    #: :func:`.loop.tune_flown`) or "study" (the study's closed forms for a
    #: force on the 27 g Crazyflie, :func:`.tuning.tune_for_payload`)
    tuning: str = "flown"
    #: the payload stiffness k_p the "study" tuning starts from: "catenary"
    #: (the study's analytic model) or "measured" (finite difference of the
    #: simulated cloth's line forces, :func:`.tuning.measured_k_p`)
    k_p_source: str = "catenary"
    #: explicit formation parameters in the scripts' units (see
    #: tuning.script_globals): spring constant k, damping B, Lennard-Jones
    #: epsilon and sigma (m).  None (the default) = tuned from the payload.
    k: Optional[float] = None
    B: Optional[float] = None
    eps: Optional[float] = None
    sigma: Optional[float] = None
    #: altitude hold of the velocity mode: vz = k_alt (h - z) (1/s)
    k_alt: float = 2.0
    #: the arena's air (drafts; the study does not measure it: chosen levels):
    #: Ornstein-Uhlenbeck turbulence sigma (m/s per axis) and correlation time
    #: (s), gust rate (1/s) and peak (m/s), all velocities multiplied by
    #: ``wind_scale``; it acts on the fabric, and on the Crazyflies' own drag
    #: if ``air_on_uavs``
    turbulence: tuple[float, float, float] = (0.3, 0.3, 0.1)
    turbulence_time: float = 0.5
    gust_rate: float = 0.2
    gust_peak: float = 0.3
    wind_scale: float = 1.0
    air_on_uavs: bool = True
    #: the rotors' downwash on the fabric (pybuzz.physics.downwash): velocity
    #: scale (1 = momentum theory from each Crazyflie's thrust, 0 = off) and
    #: turbulent intensity of each wake (standard deviation, fraction).  A
    #: chosen level: at 1.0 the inner rotors' jets load the sheet's corner
    #: triangles with ~5 g on average (peaks ~19 g), more than the fleet's
    #: lift margin, and the emulated fleet saturates and collapses, which the
    #: study's did not; at 0.5 flights without formation control (the robots
    #: drift together, the slackening sheet falls into the jets) still do
    #: (3 of 8); 0.25 is safe in every cell (see the sensitivity study)
    downwash: float = 0.25
    downwash_intensity: float = 0.2
    #: each Crazyflie's own disturbance (propwash, estimation and attitude
    #: errors): an independent OU force, sigma (N per axis) and correlation time (s)
    uav_disturbance: tuple[float, float, float] = (0.006, 0.006, 0.003)
    uav_disturbance_time: float = 0.3

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"unknown controller {self.controller!r} "
                             f"(use one of {', '.join(CONTROLLERS)})")
        if self.station not in ("groundstation", "direct"):
            raise ValueError(f"unknown station {self.station!r} (use 'groundstation' or 'direct')")
        if self.tuning not in ("flown", "study"):
            raise ValueError(f"unknown tuning {self.tuning!r} (use 'flown' or 'study')")
        if self.k_p_source not in ("catenary", "measured"):
            raise ValueError(f"unknown k_p_source {self.k_p_source!r} "
                             "(use 'catenary' or 'measured')")
        if self.n_uavs != 3:
            raise ValueError("the fabric scene has 3 Crazyflies (n_uavs must be 3)")
        if self.physics_dt <= 0 or self.control_rate <= 0 or self.record_every < 1:
            raise ValueError("physics_dt and control_rate must be > 0, record_every >= 1")
        ratio = 1.0 / (self.control_rate * self.physics_dt)
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError("the control period must be a whole number of physics steps")
        if self.window <= 0 or self.settle < 0 or self.tail < 0:
            raise ValueError("window must be > 0, settle and tail >= 0")
        for name in ("gain", "tau", "k_alt", "turbulence_time", "gust_rate", "gust_peak",
                     "uav_disturbance_time"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.wind_scale < 0 or self.downwash < 0 or self.downwash_intensity < 0:
            raise ValueError("wind_scale, downwash and downwash_intensity must be >= 0")
        for name in ("k", "B", "eps", "sigma"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0 (or None: tuned)")

    # ------------------------------------------------------------ derived values
    @property
    def spacing(self) -> float:
        """Distance between neighbours in the formation (m)."""
        return self.radius * math.sqrt(3.0)

    @property
    def control_every(self) -> int:
        """Physics steps per Buzz control step."""
        return int(round(1.0 / (self.control_rate * self.physics_dt)))

    @property
    def translation_start(self) -> float:
        """Time (s) at which the Buzz controllers take over."""
        return self.takeoff_duration + self.hover_duration

    @property
    def window_start(self) -> float:
        """Start (s) of the analysed window of translation."""
        return self.translation_start + self.settle

    @property
    def duration(self) -> float:
        """Whole flight (s)."""
        return self.window_start + self.window + self.tail

    @property
    def carried_mass(self) -> float:
        """Fabric mass carried by the fleet (kg): 0 without fabric."""
        return self.fabric_mass if self.fabric else 0.0

    @property
    def cable_length(self) -> float:
        """Half-catenary length from a Crazyflie to the sheet's centre (m):
        the fishing line plus the sheet from its corner to its centre."""
        return self.line_length + self.fabric_side / math.sqrt(3.0)

    def with_(self, **changes: object) -> "FlightConfig":
        """A copy with some fields changed."""
        return replace(self, **changes)  # type: ignore[arg-type]


def check_payload(config: FlightConfig) -> None:
    """Raise :class:`PayloadTooHeavy` if the fleet cannot lift the fabric.

    Each Crazyflie lifts ``payload_capacity`` minus its marker; the fabric
    hangs evenly from the ``n_uavs`` corners.
    """
    if not config.fabric:
        return
    if config.fabric_mass <= 0:
        raise ValueError("fabric_mass must be > 0")
    per_uav = config.payload_capacity - config.marker_mass
    fleet = config.n_uavs * per_uav
    if config.fabric_mass > fleet + 1e-12:
        raise PayloadTooHeavy(
            f"the fabric ({config.fabric_mass * 1000:.1f} g) is heavier than the fleet can lift: "
            f"{config.n_uavs} Crazyflies x ({config.payload_capacity * 1000:.1f} g payload - "
            f"{config.marker_mass * 1000:.1f} g marker) = {fleet * 1000:.1f} g "
            f"(a Crazyflie weighs {CRAZYFLIE_MASS * 1000:.0f} g and lifts "
            f"{CRAZYFLIE_LIFT * 1000:.0f} g)")


@dataclass(frozen=True, eq=False)
class FlightResult:
    """What one flight produced.

    ``t`` (T,) seconds from the start of the flight; ``positions`` (T, 3, 3)
    metres (time, Crazyflie, x/y/z), true positions at the recording rate.
    """

    config: FlightConfig
    seed: int
    t: np.ndarray
    positions: np.ndarray
    robots: tuple[str, ...]
    #: the study's metric on the analysed window
    cooperation: Cooperation
    window_start: float
    window_end: float
    #: smallest 3-D distance between two Crazyflies over the whole flight (m)
    min_separation: float
    #: physics steps, per Crazyflie, at its thrust limit (thrust >= 99.9 % of
    #: the 42 g maximum), and at any limit of its controller (thrust or the
    #: 20 degree tilt limit); the largest thrust used, as a fraction of the maximum
    thrust_limited_steps: tuple[int, ...]
    saturated_steps: tuple[int, ...]
    max_thrust_fraction: float
    #: distances between neighbours over the analysed window (m): min, max
    spacing_range: tuple[float, float]
    #: Buzz control steps run and wall-clock seconds the flight took
    control_steps: int
    wall_time: float = field(default=0.0, compare=False)
    #: which loop flew it: "direct" (CommHub + VMs + bodies) or "groundstation"
    station: str = "direct"
    scripts_errors: tuple[str, ...] = ()

    @property
    def thrust_limited(self) -> bool:
        """Whether any Crazyflie hit its thrust limit."""
        return any(n > 0 for n in self.thrust_limited_steps)

    def window_slice(self) -> slice:
        """Indices of the analysed window in :attr:`t`."""
        i0 = int(np.searchsorted(self.t, self.window_start - 1e-9))
        i1 = int(np.searchsorted(self.t, self.window_end + 1e-9))
        return slice(i0, i1)

    def same_trajectory(self, other: "FlightResult") -> bool:
        """Bit-identical times and positions."""
        return (self.t.shape == other.t.shape and bool(np.array_equal(self.t, other.t))
                and bool(np.array_equal(self.positions, other.positions)))


def flight_seed(protocol_seed: int, index: int) -> int:
    """Seed of flight ``index`` (0-based, over the whole protocol) of a protocol run
    with ``protocol_seed``: independent streams from one seed."""
    ss = np.random.SeedSequence([int(protocol_seed), int(index)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])
