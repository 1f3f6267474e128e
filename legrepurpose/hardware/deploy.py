"""One logged trial on the robot: the policy at 100 Hz on telemetry, every byte and sample written as it comes.

`run_trial` connects (`RobotLink`), does the handshake, STREAM 100 and
ENABLE 1, then, for `duration_s` seconds of the robot's own clock (the
telemetry time stamps, so dropped frames do not stretch a trial), builds the
observation of each new sample with `observation.build_observation` (real
sensors bring their own noise and latency: none is added), runs the policy
and sends target = nominal + 0.5 x action (`task.limits.ACTION_SCALE_RAD`; the
action clipped to the policy's `action_bound`, 1 by default, as in training),
clipped to the joint limits before it leaves the host (rounded inward to
float32, so the firmware never has to clip). However the trial ends (its
clock, Ctrl-C, an exception, a telemetry timeout, a watchdog trip, a lost
port) ENABLE 0 and STREAM 0 are sent (`link.safe_stop()`) before the port
closes.

A trial folder (`trial_log.TrialLog`) holds, each file flushed row by row so
a crash keeps what came before:

- raw.bin: every byte received, undecoded;
- telemetry.csv: `TELEMETRY_COLUMNS`, one row per telemetry frame received;
- commands.csv: `COMMAND_COLUMNS`, one row per TARGETS frame sent
  (t_host_s: seconds since the trial's start on the host's monotonic clock);
- meta.json: design, condition, port, policy, firmware, robot id, torque
  constants, start time, frame counts, whether the trial completed, and
  whether the robot was virtual; written at the start with completed=false
  and rewritten when the trial ends.

No torch and no PyBullet here: a checkpoint is loaded (torch, in
`host_policy.resolve_policy`) only when a path is given as the policy.
"""

from __future__ import annotations

import dataclasses
import datetime
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from legrepurpose.hardware import protocol as p
from legrepurpose.hardware.host_policy import policy_latency_s, resolve_policy
from legrepurpose.hardware.link import LinkConfig, LinkTimeout, RobotLink, RobotLinkError
from legrepurpose.hardware.trial_log import TrialLog
from legrepurpose.hardware.virtual_config import is_virtual_robot_id
from legrepurpose.robot.design import Design, DesignError, get_design
from legrepurpose.task.limits import ACTION_SCALE_RAD, INPUT_LIMITS, INPUT_UNITS
from legrepurpose.task.observation import advance_clock, build_observation, design_vector, sensor_vector

_log = logging.getLogger(__name__)

CONTROL_PERIOD_S = 0.01
"""The policy's step: 100 Hz, as in training."""
TELEMETRY_HZ = 100
"""Telemetry rate a trial asks for by default."""
MAX_DURATION_S = 600.0
"""Longest trial accepted, s."""
MAX_POLICY_LATENCY_S = 0.008
"""A policy slower than this per call cannot keep the 100 Hz loop (with the link's own work) and is refused."""
TORQUE_ON_TIMEOUT_S = 1.0
"""Telemetry must show torque on within this long after ENABLE 1 was acknowledged."""


class TrialAborted(RuntimeError):
    """A trial that did not run to its end; `result` describes what was logged."""

    def __init__(self, message: str, result: TrialResult) -> None:
        super().__init__(message)
        self.result = result


@dataclass(frozen=True)
class TrialResult:
    """What one trial produced (the folder's meta.json says the same and more)."""

    out_dir: Path
    completed: bool
    virtual: bool
    telemetry_rows: int
    """Telemetry frames received and logged."""
    target_frames: int
    """TARGETS frames sent."""
    frames_received: int
    """Good frames of every type the link decoded."""
    bad_frames: int
    """Frames the link dropped (bad CRC, bad length, unknown type)."""
    robot_elapsed_s: float
    """Trial time on the robot's clock, from the first torque-on sample to the last one used, s."""
    host_elapsed_s: float
    """Wall-clock time from ENABLE 1 to the end of the control loop, s."""
    error: str | None = None


# --- pure helpers ---


def float32_safe_limits(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """[8] lower and upper joint limits (rad) rounded inward to float32: a clipped target stays inside on the wire."""
    lower = np.array([lo for lo, _ in design.joint_limits_rad()], dtype=np.float64)
    upper = np.array([hi for _, hi in design.joint_limits_rad()], dtype=np.float64)
    lo32, hi32 = lower.astype(np.float32), upper.astype(np.float32)
    lo32 = np.where(lo32 < lower, np.nextafter(lo32, np.float32(np.inf)), lo32)
    hi32 = np.where(hi32 > upper, np.nextafter(hi32, np.float32(-np.inf)), hi32)
    return lo32.astype(np.float64), hi32.astype(np.float64)


def targets_from_action(action: np.ndarray, nominal_q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                        action_bound: float = 1.0) -> np.ndarray:
    """Joint targets (rad) = clip(nominal + ACTION_SCALE_RAD x clip(action, -b, b), lower, upper) with b the policy's
    `action_bound` (`EnvConfig.action_bound`, as in training); shapes [..., 8]."""
    return np.clip(nominal_q + ACTION_SCALE_RAD * np.clip(action, -action_bound, action_bound), lower, upper)


def _as_float(value) -> float:
    """`value` as a float; NaN (which fails every range check) if it is not a real number."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def check_task_input(name: str, value) -> None:
    """ValueError naming the field and its range unless |value| <= task.limits.INPUT_LIMITS[name] (what the policy was
    trained on)."""
    hi = INPUT_LIMITS[name]
    if not -hi <= _as_float(value) <= hi:
        raise ValueError(f"{name} must be in [{-hi:g}, {hi:g}] {INPUT_UNITS[name]}; got {value!r}")


def check_trial_inputs(design_index: int, vx: float, wz: float, fx: float, fz: float, duration_s: float,
                       telemetry_hz: int = TELEMETRY_HZ) -> None:
    """ValueError naming the field and its allowed range unless every input is one the policy can take."""
    try:
        get_design(design_index)
    except DesignError as e:
        raise ValueError(str(e)) from None
    for name, value in (("vx", vx), ("wz", wz), ("fx", fx), ("fz", fz)):
        check_task_input(name, value)
    if not 0 < _as_float(duration_s) <= MAX_DURATION_S:
        raise ValueError(f"duration must be in (0, {MAX_DURATION_S:g}] s; got {duration_s!r}")
    if not (isinstance(telemetry_hz, int) and CONTROL_PERIOD_S * telemetry_hz >= 1 and
            telemetry_hz <= p.MAX_STREAM_RATE_HZ):
        raise ValueError(f"telemetry_hz must be an integer in [{1 / CONTROL_PERIOD_S:g}, {p.MAX_STREAM_RATE_HZ}] Hz; "
                         f"got {telemetry_hz!r}")


# --- the policy step ---


class Controller:
    """The host's policy step: telemetry -> observation -> action -> joint targets, remembering the last action."""

    def __init__(self, design: Design, policy: Callable[[np.ndarray], np.ndarray], vx: float, wz: float,
                 fx: float, fz: float) -> None:
        self.policy = policy
        self.nominal = np.array([design.nominal_joint_angles_rad()])
        self.lower, self.upper = float32_safe_limits(design)
        self.design_vector = design_vector(design)[None]
        self.command = np.array([[vx, wz]])
        self.force_application = np.array([[0.0, 0.0, fx, fz]])  # p = 0: the body centre
        self.last_action = np.zeros((1, p.N_JOINTS))
        # A policy trained with a gait clock gets one here too: it advances one control period per policy step,
        # as in the simulation (`env.EnvConfig.gait_clock_hz`), from phase 0 at the trial's start.
        self.clock_hz = float(getattr(policy, "gait_clock_hz", 0.0))
        self.clock_phase = np.zeros(1)
        # Actions are clipped to the bound the policy trained with (`env.EnvConfig.action_bound`; 1 by default).
        self.action_bound = float(getattr(policy, "action_bound", 1.0))

    def observation(self, tel: p.Telemetry) -> np.ndarray:
        """[1, 46] float32 observation of one telemetry sample ([1, 48] for a policy with a gait clock)."""
        sensors = sensor_vector(np.array([tel.q_rad]), np.array([tel.dq_rad_per_s]), np.array([tel.gravity]),
                                np.array([tel.gyro_rad_per_s]))
        obs = build_observation(self.command, sensors, self.nominal, self.last_action, self.design_vector,
                                self.force_application, self.clock_phase if self.clock_hz > 0 else None)
        return obs.astype(np.float32)

    def step(self, tel: p.Telemetry) -> np.ndarray:
        """[8] joint targets (rad) for the newest sample; ValueError if the policy's action is not 8 finite values."""
        action = np.asarray(self.policy(self.observation(tel)), dtype=np.float64)
        if action.size != p.N_JOINTS or not np.all(np.isfinite(action)):
            raise ValueError(f"policy must return 8 finite actions; got {action!r}")
        self.last_action = np.clip(action.reshape(1, p.N_JOINTS), -self.action_bound, self.action_bound)
        self.clock_phase = advance_clock(self.clock_phase, self.clock_hz, CONTROL_PERIOD_S)
        return targets_from_action(self.last_action, self.nominal, self.lower, self.upper, self.action_bound)[0]


# --- the trial ---


def _retry(command: Callable[[], None], what: str, attempts: int = 3) -> None:
    """ENABLE and STREAM are idempotent: send again when an ACK was lost (a noisy line)."""
    for k in range(attempts):
        try:
            return command()
        except LinkTimeout:
            if k == attempts - 1:
                raise
            _log.warning("no ACK of %s; sending it again", what)


def _elapsed_us(t_us: int, start_us: int) -> int:
    """Robot time between two telemetry stamps, us (the u32 counter wraps every 71.6 min)."""
    return (t_us - start_us) % (1 << 32)


class _TrialLoop:
    """The control loop of one trial and its running counts."""

    def __init__(self, link: RobotLink, log: TrialLog, controller: Controller, duration_s: float,
                 telemetry_hz: int, telemetry_timeout_s: float) -> None:
        self.link, self.log, self.ctl = link, log, controller
        self.duration_us = int(round(duration_s * 1e6))
        # Policy steps on a CONTROL_PERIOD_S grid of robot time, on the first sample within half a telemetry
        # period of each grid point: exactly 100 Hz on average at any telemetry rate, never two steps per point.
        self.period_us = int(round(1e6 * CONTROL_PERIOD_S))
        self.slack_us = int(round(0.5e6 / telemetry_hz))
        self.next_step_us = 0
        self.timeout_s = telemetry_timeout_s
        self.start_us: int | None = None
        self.elapsed_us = 0
        self.status_seen = 0
        self.t0 = time.monotonic()

    def log_samples(self, samples) -> None:
        for s in samples:
            self.log.telemetry(s.telemetry)
            if self.start_us is not None:
                self.status_seen |= s.telemetry.status

    def run(self) -> None:
        """Until `duration_s` of robot time has passed since the first torque-on sample; raises on any failure."""
        enabled_at = time.monotonic()
        while True:
            samples = [self.link.telemetry(timeout_s=self.timeout_s), *self.link.drain_telemetry()]
            self.log_samples(samples)
            tel = samples[-1].telemetry
            if self.start_us is None:
                if not tel.torque_enabled:
                    if time.monotonic() - enabled_at > TORQUE_ON_TIMEOUT_S:
                        raise RobotLinkError(f"telemetry shows torque off {TORQUE_ON_TIMEOUT_S} s after ENABLE 1")
                    self._act(tel)  # a sample from before ENABLE took effect: act on it, the clock waits
                    continue
                self.start_us = tel.t_us
                self.status_seen |= tel.status
            self._check_robot(tel)
            self.elapsed_us = _elapsed_us(tel.t_us, self.start_us)
            if self.elapsed_us >= self.duration_us:
                return
            if self.elapsed_us + self.slack_us >= self.next_step_us:
                self._act(tel)
                self.next_step_us = ((self.elapsed_us + self.slack_us) // self.period_us + 1) * self.period_us

    def _act(self, tel: p.Telemetry) -> None:
        targets = self.ctl.step(tel)
        self.link.send_targets(targets)
        self.log.command(time.monotonic() - self.t0, targets)

    @staticmethod
    def _check_robot(tel: p.Telemetry) -> None:
        if tel.watchdog_tripped:
            raise RobotLinkError("robot watchdog tripped: no TARGETS reached it for 200 ms (host stalled?)")
        if tel.servo_fault:
            raise RobotLinkError("robot reports a servo fault")
        if not tel.torque_enabled:
            raise RobotLinkError("robot turned torque off during the trial")


def _design_meta(index: int, design: Design) -> dict:
    return {"index": index, "name": design.name, "front": design.front.name, "rear": design.rear.name,
            "mass_kg": design.total_mass_kg}


def _now_iso() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds")


def run_trial(port_url: str, design_index: int, policy, vx: float, wz: float, fx: float, fz: float,
              duration_s: float, out_dir: str | Path, condition=None, *, telemetry_hz: int = TELEMETRY_HZ,
              telemetry_timeout_s: float = 0.2, virtual: bool | None = None, overwrite: bool = False) -> TrialResult:
    """Run and log one trial (see the module docstring); TrialAborted if it did not run to its end.

    policy: 'zero', a checkpoint path or a callable obs [n, 46] float32 -> actions [n, 8].
    vx (m/s), wz (rad/s): the velocity command; fx, fz (N): the load at the body centre, heading frame,
    as the policy is told it. condition: anything JSON-able, stored in meta.json. virtual: None reads
    it from the INFO robot id. A folder that already holds a trial is refused unless overwrite=True.
    Before the port opens the policy is called 6 times on a neutral observation (warm-up, and a
    policy slower than MAX_POLICY_LATENCY_S is refused). KeyboardInterrupt propagates after the stop
    commands were sent.
    """
    check_trial_inputs(design_index, vx, wz, fx, fz, duration_s, telemetry_hz)
    if (Path(out_dir) / "meta.json").exists() and not overwrite:
        raise ValueError(f"{out_dir} already holds a trial (meta.json); choose another folder or overwrite=True")
    design = get_design(design_index)
    policy = resolve_policy(policy)
    latency_s = policy_latency_s(policy)
    if latency_s > MAX_POLICY_LATENCY_S:
        raise ValueError(f"policy takes {1e3 * latency_s:.1f} ms a step; the 100 Hz loop needs at most "
                         f"{1e3 * MAX_POLICY_LATENCY_S:.0f} ms (robot not touched)")
    controller = Controller(design, policy, vx, wz, fx, fz)
    log = TrialLog(out_dir)
    meta = {"design": _design_meta(design_index, design), "condition": condition, "port": port_url,
            "policy": policy.label, "policy_latency_ms": 1e3 * latency_s, "velocity_command": [vx, wz],
            "force_application": [0.0, 0.0, fx, fz],
            "duration_s": duration_s, "telemetry_hz": telemetry_hz, "start_time": _now_iso(), "completed": False,
            "virtual": virtual, "firmware_version": None, "robot_id": None, "torque_constants_nm_per_a": None}
    log.meta(meta)
    link = RobotLink(LinkConfig(url=port_url), raw_sink=log.raw)
    loop = _TrialLoop(link, log, controller, duration_s, telemetry_hz, telemetry_timeout_s)
    error: BaseException | None = None
    connected, enabled_at = False, None
    try:
        link.connect()
        connected = True
        info = link.handshake()
        meta.update(firmware_version=info.firmware_version, robot_id=info.robot_id,
                    torque_constants_nm_per_a=list(info.torque_constants_nm_per_a),
                    virtual=is_virtual_robot_id(info.robot_id) if virtual is None else virtual)
        log.meta(meta)
        _retry(lambda: link.stream(telemetry_hz), f"STREAM {telemetry_hz}")
        _retry(lambda: link.enable(True), "ENABLE 1")
        enabled_at = time.monotonic()
        loop.run()
    except BaseException as e:  # noqa: BLE001 -- recorded, then re-raised below
        error = e
    finally:
        host_elapsed = time.monotonic() - enabled_at if enabled_at is not None else 0.0
        meta["safe_stop_confirmed"] = link.safe_stop() if connected else False
        loop.log_samples(link.drain_telemetry())  # what came in up to STREAM 0's ACK
        link.close()
        log.close()
        result = _finish(meta, log, link, loop, error, host_elapsed)
    if error is None:
        return result
    if isinstance(error, Exception):
        raise TrialAborted(f"trial in {log.dir} aborted: {error}", result) from error
    raise error  # KeyboardInterrupt, SystemExit: the stop commands are out, let it through


def _finish(meta: dict, log: TrialLog, link: RobotLink, loop: _TrialLoop, error: BaseException | None,
            host_elapsed_s: float) -> TrialResult:
    """Rewrite meta.json with how the trial ended; the TrialResult."""
    stats = link.stats
    bad = stats.bad_crc + stats.bad_length + stats.unknown_type
    errors = [dataclasses.asdict(e) for e in link.pop_errors()]
    meta.update(
        completed=error is None, error=None if error is None else f"{type(error).__name__}: {error}",
        end_time=_now_iso(), frames_received=stats.frames_ok, bad_frames=bad, link_stats=dataclasses.asdict(stats),
        telemetry_rows=log.telemetry_rows, target_frames=log.command_rows,
        robot_elapsed_s=loop.elapsed_us / 1e6, host_elapsed_s=host_elapsed_s, status_bits_seen=loop.status_seen,
        robot_errors=errors[-20:], n_robot_errors=len(errors),
    )
    log.meta(meta)
    return TrialResult(log.dir, error is None, bool(meta["virtual"]), log.telemetry_rows, log.command_rows,
                       stats.frames_ok, bad, loop.elapsed_us / 1e6, host_elapsed_s, meta["error"])
