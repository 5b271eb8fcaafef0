"""One flight of the fabric study: ``run_flight(config, seed) -> FlightResult``.

The flight goes through the ground station as on hardware
(``config.station == "groundstation"``, the default,
:class:`GroundStationFlight`): a :class:`pybuzz.groundstation.GroundStation`
on a virtual clock, three :class:`.world.WorldCrazyflie` emulators reached
by real cflib as ``emu://N`` (the same :class:`pybuzz.links.CrazyflieLink`
that flies a real Crazyflie), localised by the station's simulated motion
capture; the emulators' bodies belong to one :class:`.world.FabricWorld`
that integrates them with the fabric.

1. **take-off** -- every Crazyflie climbs from its platform to
   ``takeoff_height`` (on-board high-level commander), then hovers until
   ``translation_start``;
2. **translation** -- at ``control_rate`` the positions go to a
   :class:`pybuzz.CommHub` (neighbours, ``pose``), every VM runs ``step()``
   of the controller script (``spring_damper.bzz`` / ``lennard_jones.bzz``;
   the no-fabric flight runs spring_damper.bzz with the formation term off),
   and each VM's ``velocity(vx, vy)`` call becomes its Crazyflie's streamed
   velocity setpoint (height held at ``takeoff_height``);
3. the physics runs at ``1 / physics_dt`` and every step is recorded; the
   Crazyflies land after the recorded flight.

``config.station == "direct"`` (:class:`DirectStation`) runs the same loop
without links (setpoints straight to the bodies, a smooth position ramp for
the take-off): no cflib needed, and about as fast.
"""
from __future__ import annotations

import importlib.util
import logging
import math
import time
from pathlib import Path
from typing import Any, Callable, Union

import numpy as np

from ...analysis.deviation import cooperation
from ...physics.catenary import CatenaryError
from ... import paths
from ...physics.catenary import polygon_angles
from ...physics.uav import CrazyflieParams
from .config import CONTROLLERS, DESIGN_GAIN, FlightConfig, FlightResult, check_payload
from .loop import FlownLoop, formation_modes, tune_flown
from .tuning import measured_k_p, script_globals, tune_critical, tune_for_payload
from .world import FabricWorld, pairwise_distances

__all__ = ["run_flight", "DirectStation", "controller_globals", "script_path"]

logger = logging.getLogger(__name__)

Recorder = Callable[[FabricWorld], None]


def script_path(config: FlightConfig, scripts_dir: Union[str, Path, None] = None) -> Path:
    """The Buzz script flown by ``config.controller``."""
    d = Path(scripts_dir) if scripts_dir is not None else paths.scripts_dir()
    p = d / CONTROLLERS[config.controller]
    if not p.exists():
        raise FileNotFoundError(f"{p}: controller script not found "
                                "(set PYBUZZ_SCRIPTS_DIR to the directory of the Buzz scripts)")
    return p


def controller_globals(config: FlightConfig) -> dict[str, float]:
    """The globals given to every VM: the formation parameters (``config.tuning``:
    "flown", :func:`.loop.tune_flown` on the vehicles' velocity loop, or
    "study", the closed forms of :func:`.tuning.tune_for_payload`; the
    formation's spacing as rest length), the goal far ahead along +x (so the
    window is pure constant-velocity translation), the speed."""
    if config.tuning == "flown":
        g = flown_globals(config)
    else:
        try:
            # without fabric the same (unused: w_form = 0) parameters are computed
            tuning = tune_for_payload(config.fabric_mass, config.cable_length, config.radius,
                                      n=config.n_uavs)
            if config.k_p_source == "measured":
                tuning = tune_critical(measured_k_p(config), polygon_angles(config.n_uavs),
                                       tuning.mass)
        except CatenaryError as exc:
            raise ValueError(f"cannot tune the formation for this fabric: {exc}") from exc
        g = script_globals(tuning, config.spacing, gain=config.gain, tau=config.tau,
                           dt=1.0 / config.control_rate)
    g.update({name: float(getattr(config, name)) for name in ("k", "B", "eps", "sigma")
              if getattr(config, name) is not None})
    travel = config.speed * (config.duration - config.translation_start)
    g.update({"goal_x": config.start_x + travel + 10.0, "goal_y": config.start_y,
              "speed": config.speed, "slow_radius": 0.2, "w_goal": 1.0,
              "w_form": 0.0 if config.controller == "none" else 1.0, "max_speed": 1.0})
    return g


def flown_loop(config: FlightConfig) -> FlownLoop:
    """The formation loop of ``config``'s vehicles as flown (:class:`.loop.FlownLoop`)."""
    return FlownLoop.from_params(CrazyflieParams(), config.physics_dt, 1.0 / config.control_rate,
                                 config.tau, extra_mass=config.marker_mass)


def flown_globals(config: FlightConfig) -> dict[str, float]:
    """``k``, ``B`` (spring-damper) and ``eps`` (Lennard-Jones, no damper) of the
    "flown" tuning in the scripts' units, scaled by ``gain / DESIGN_GAIN``;
    ``l0 = sigma`` = the spacing; the estimator's ``tau`` and ``dt``."""
    loop = flown_loop(config)
    modes = tuple(sorted(set(formation_modes(config.n_uavs)) | {2.0}))
    sd = tune_flown(loop, modes)
    lj = tune_flown(loop, modes, damper=False)
    f = config.gain / DESIGN_GAIN
    return {"k": sd.K * f, "B": sd.D * f, "eps": lj.K * f, "l0": config.spacing,
            "sigma": config.spacing, "tau": float(config.tau), "dt": 1.0 / config.control_rate}


def _smooth(tau: float) -> tuple[float, float]:
    t = min(max(tau, 0.0), 1.0)
    return t * t * t * (10.0 + t * (-15.0 + 6.0 * t)), 30.0 * t * t * (1.0 - t) * (1.0 - t)


class DirectStation:
    """The ground station's loop without links: CommHub + VMs -> body setpoints.

    ``takeoff`` and ``fly`` advance the world themselves (virtual clock) and
    call ``record(world)`` after every physics step.
    """

    name = "direct"

    def __init__(self, config: FlightConfig, script: Path, params: dict[str, float],
                 record: Recorder) -> None:
        from ...hub import CommHub

        self.config = config
        self.record = record
        self.errors: list[str] = []
        self.hub = CommHub(config.comm_range, pose=True,
                           log=lambda rid, line: logger.debug("[R%d] %s", rid, line))
        self.vms = self.hub.spawn(range(config.n_uavs), str(script), init=False)
        for vm in self.vms:
            for k, v in params.items():
                vm.globals[k] = v
            vm.call("init")
        self.control_steps = 0

    def takeoff(self, world: FabricWorld) -> None:
        """Smooth climb from the platforms to ``takeoff_height``, then hover."""
        c = self.config
        starts = world.positions
        n_climb = int(round(c.takeoff_duration / c.physics_dt))
        n_hover = int(round(c.hover_duration / c.physics_dt))
        for k in range(n_climb + n_hover):
            s, ds = _smooth((k + 1) / n_climb if n_climb else 1.0)
            for b, p0 in zip(world.bodies, starts):
                z = p0[2] + (c.takeoff_height - p0[2]) * s
                vz = (c.takeoff_height - p0[2]) * ds / c.takeoff_duration if n_climb else 0.0
                b.set_position_setpoint((p0[0], p0[1], z), velocity_ff=(0.0, 0.0, vz))
            world.step()
            self.record(world)

    def fly(self, world: FabricWorld, duration: float) -> None:
        """Run the Buzz behaviour for ``duration`` seconds."""
        c = self.config
        steps = int(round(duration / c.physics_dt))
        every = c.control_every
        for k in range(steps):
            if k % every == 0:
                self._control(world)
            world.step()
            self.record(world)

    def _control(self, world: FabricWorld) -> None:
        c = self.config
        pos = world.positions
        yaw = world.yaws
        self.hub.step(pos, yaw)
        self.control_steps += 1
        for err in self.hub.errors[len(self.errors):]:
            self.errors.append(str(err))
            logger.error("script error: %s", err)
        cmd = self.hub.last_call("velocity", 2)
        for i, b in enumerate(world.bodies):
            vx, vy = cmd[i]
            if not (math.isfinite(vx) and math.isfinite(vy)):
                vx = vy = 0.0       # no command this step: hover
            cy, sy = math.cos(b.yaw), math.sin(b.yaw)   # robot frame -> world
            wx, wy = cy * vx - sy * vy, sy * vx + cy * vy
            vz = c.k_alt * (c.takeoff_height - b.position[2])
            b.set_velocity_setpoint((wx, wy, vz))

    def close(self) -> None:
        self.hub.close()


class GroundStationFlight:
    """The flight through :class:`pybuzz.groundstation.GroundStation`, as on hardware.

    Each Crazyflie is a :class:`.world.WorldCrazyflie` emulator attached as
    ``emu://N`` and reached by real cflib through a
    :class:`pybuzz.links.CrazyflieLink`, localised by the station's
    simulated motion capture and fed its position; the station's virtual
    clock steps the three emulators' commanders, then the world, every
    ``physics_dt``.  Take-off is the on-board high-level commander's; the
    scripts' ``velocity(vx, vy)`` is the contract's ``set_velocity`` (robot
    frame, height held at ``takeoff_height``), through the station's safety
    filter (minimum separation 10 cm).
    """

    name = "groundstation"
    #: emu:// indices used by the experiment (unique per process)
    _next_index = [900]

    def __init__(self, config: FlightConfig, script: Path, params: dict[str, float],
                 record: Recorder, world: FabricWorld) -> None:
        if importlib.util.find_spec("cflib") is None:
            raise RuntimeError("station 'groundstation' flies through cflib: install it "
                               "(pip install 'pybuzz[crazyflie]') or use station='direct'")
        from ...groundstation import GroundStation, SafetyConfig, VirtualClock
        from ...links.emulated import driver
        from .world import WorldCrazyflie

        self.config = config
        self.params = params
        self.world = world
        self.errors: list[str] = []
        self.control_steps = 0
        self._recording = True
        self.clock = VirtualClock(substep=config.physics_dt)
        self.gs = GroundStation(
            str(script), comm_range=config.comm_range, rate_hz=config.control_rate,
            clock=self.clock, takeoff_height=config.takeoff_height,
            safety=SafetyConfig(min_separation=0.10, max_speed=1.0),
            globals=params, altitude_gain=config.k_alt,
            log=lambda rid, line: logger.debug("[R%d] %s", rid, line))
        self.indices: list[int] = []
        self.emulators = []
        for i in range(config.n_uavs):
            idx = GroundStationFlight._next_index[0]
            GroundStationFlight._next_index[0] += 1
            em = WorldCrazyflie.make(world, i, idx)
            driver.attach(em, idx)
            self.indices.append(idx)
            self.emulators.append(em)
            self.gs.add_crazyflie(f"emu://{idx}", robot_id=i)
            self.clock.add(em.step)

        def physics(h: float) -> None:
            world.step(h)
            if self._recording:
                record(world)

        self.clock.add(physics)

    def takeoff(self, world: FabricWorld) -> None:
        gs = self.gs
        gs.connect()
        for v in gs.vehicles:
            if v.vm is None or not v.in_hub:
                raise RuntimeError(f"{v.name}: {v.reason or 'not connected'}")
        gs.takeoff(self.config.takeoff_height)
        while self.clock.now() < self.config.translation_start - 1e-9:
            gs.tick()

    def fly(self, world: FabricWorld, duration: float) -> None:
        gs = self.gs
        t0 = gs.ticks
        gs.fly(duration)
        self.control_steps = gs.ticks - t0
        for err in gs.hub.errors if gs.hub is not None else []:
            self.errors.append(str(err))
        for v in gs.vehicles:
            if v.status != "flying":
                self.errors.append(f"{v.name}: {v.status} ({v.reason})")
        self._recording = False
        world.tracking = False
        gs.land_all()

    def close(self) -> None:
        from ...links.emulated import driver

        try:
            self.gs.close()
        finally:
            for idx in self.indices:
                if idx in driver.attached():
                    driver.detach(idx)


def make_station(config: FlightConfig, record: Recorder, world: FabricWorld,
                 scripts_dir: Union[str, Path, None] = None, station: str = "direct") -> Any:
    """The loop that flies the flight: ``"direct"`` (:class:`DirectStation`)
    or ``"groundstation"`` (:class:`GroundStationFlight`)."""
    script = script_path(config, scripts_dir)
    params = controller_globals(config)
    if station == "direct":
        return DirectStation(config, script, params, record)
    if station == "groundstation":
        return GroundStationFlight(config, script, params, record, world)
    raise ValueError(f"unknown station {station!r} (use 'direct' or 'groundstation')")


def run_flight(config: FlightConfig, seed: int,
               scripts_dir: Union[str, Path, None] = None) -> FlightResult:
    """Fly one flight; a pure function of ``(config, seed)``.

    Raises :class:`.config.PayloadTooHeavy` before anything flies if the
    fleet cannot lift the fabric.
    """
    check_payload(config)
    wall0 = time.perf_counter()
    world = FabricWorld(config, seed)
    n_total = int(round(config.duration / config.physics_dt))
    n_rec = n_total // config.record_every + 2
    t_rec = np.empty(n_rec)
    p_rec = np.empty((n_rec, config.n_uavs, 3))
    count = [0]

    def record(w: FabricWorld) -> None:
        if w.steps % config.record_every or count[0] >= n_rec:
            return
        i = count[0]
        t_rec[i] = round(w.time, 9)
        p_rec[i] = w.positions
        count[0] = i + 1

    record(world)
    loop = make_station(config, record, world, scripts_dir, config.station)
    try:
        loop.takeoff(world)
        loop.fly(world, config.duration - config.translation_start)
    finally:
        loop.close()
    n = count[0]
    t, p = t_rec[:n].copy(), p_rec[:n].copy()
    w0, w1 = config.window_start, config.window_start + config.window
    m = (t >= w0 - 1e-9) & (t <= w1 + 1e-9)
    coop = cooperation(t[m], p[m])
    spacing = pairwise_distances(p[m])
    return FlightResult(
        config=config, seed=int(seed), t=t, positions=p,
        robots=tuple(f"R{i}" for i in range(config.n_uavs)), cooperation=coop,
        window_start=w0, window_end=w1, min_separation=float(world.min_separation),
        thrust_limited_steps=tuple(int(s) for s in world.thrust_limited_steps),
        saturated_steps=tuple(int(s) for s in world.saturated_steps),
        max_thrust_fraction=float(world.max_thrust),
        spacing_range=(float(spacing.min()), float(spacing.max())),
        control_steps=int(loop.control_steps), wall_time=time.perf_counter() - wall0,
        station=loop.name, scripts_errors=tuple(loop.errors))
