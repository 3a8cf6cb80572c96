"""A CiA 402 servo-drive emulator on python-canopen's :class:`~canopen.LocalNode`.

:class:`DriveEmulator` puts one emulated drive per node id on a CAN bus
(python-can's ``virtual`` bus in tests, any interface by hand: ``robocrane
devices drive-emulator``), each serving the object dictionary of
:func:`~robocrane.devices.canopen402.cia402_object_dictionary` through its SDO
server. What a master sees is what a real drive does:

* **NMT**: boot-up message at power-on, pre-operational, then the master's
  commands; reset node / reset communication boot again. PDOs are processed
  only in operational. The heartbeat producer runs at 0x1017 (canopen's
  :class:`~canopen.nmt.NmtSlave`).
* **PDOs**: whatever mapping the master wrote by SDO (0x1400–0x1A03) is read
  back when the node goes operational; RPDOs act on receipt, TPDOs with a
  synchronous transmission type ``n`` go out on every ``n``-th SYNC.
* **the 402 state machine** on the controlword (shutdown, switch on, enable
  operation, disable voltage, quick stop with option code 2, fault reset on
  the rising edge of bit 7), coded on the statusword.
* **modes**: profile position (trapezoid on 0x6081/0x6083/0x6084, the
  new-set-point handshake, change-set-immediately, halt), profile velocity,
  cyclic synchronous position (velocity feed-forward from consecutive
  targets) and cyclic synchronous torque (0x6071 per mille of 0x6076).
* **a motor model** integrated in a background thread every ``step_s``:
  rotor inertia, Coulomb and viscous friction and an external load torque,
  driven by a velocity PI loop (position modes add a P position loop) whose
  output saturates at 0x6072; a disabled or faulted drive holds its brake.
* **faults**: a following error beyond 0x6065 for 0x6066 ms, or an injected
  one (:meth:`DriveEmulator.inject_fault`), takes the drive to *fault*, sets
  0x603F and 0x1001 and sends an EMCY; a fault reset sends the EMCY reset.
  :meth:`~DriveEmulator.drop_heartbeat` stops a node's heartbeat,
  :meth:`~DriveEmulator.silence` makes it fall off the bus and
  :meth:`~DriveEmulator.drop_rpdos` loses frames on their way to it.
* **supervision of the master**: the consumer heartbeat 0x1016 (from the first
  heartbeat heard) and the SYNC watchdog 0x1006 (in operational); a loss sends
  EMCY 0x8130 / 0x8100 and acts on 0x6007 (1 fault, 2 disable voltage, 3 quick
  stop), so a drive stops by itself when its master dies or the bus is cut.
* **limits and inputs**: software position limits 0x607D (targets clamped, a
  profile-velocity drive stops at them); limit switches at positions set with
  :meth:`~DriveEmulator.set_limit_switches` (0x60FD bits 0/1; a rising one
  quick-stops the drive outside homing); :meth:`~DriveEmulator.set_input` and
  :meth:`~DriveEmulator.estop` (the interlock bit, optionally with safe torque
  off: torque off at once, brake on, no enable while pressed).
* **homing** (mode 6): methods 17/18 (on the negative/positive limit switch:
  out at 0x6099:1 to the switch, back at 0x6099:2 to its edge) and 35/37 (the
  current position); the position becomes 0x607C at the mark; other methods
  end in a homing error (statusword bit 13).
* **start-up**: with ``probe`` the emulator first asks the bus whether any of
  its node ids answers already (a stale emulator on a shared group) and refuses.

Positions are in drive counts (float inside, INTEGER32 with wrap on the bus),
velocities in counts/s, torques in N·m at the motor shaft.
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Final

from robocrane.devices.canopen402 import (
    CW_FAULT_RESET,
    CW_HALT,
    CW_NEW_SETPOINT,
    DIN_NEGATIVE_LIMIT,
    DIN_POSITIVE_LIMIT,
    ERROR_REGISTER_BITS,
    HEARTBEAT_ERROR_CODE,
    SW_FOLLOWING_ERROR,
    SW_HOMING_ATTAINED,
    SW_HOMING_ERROR,
    SW_INTERNAL_LIMIT,
    SW_SETPOINT_ACK,
    SW_TARGET_REACHED,
    SYNC_ERROR_CODE,
    Cia402State,
    OpMode,
    cia402_object_dictionary,
    open_network,
)
from robocrane.errors import RobocraneError

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_STEP_S", "DriveEmulator", "EmulatedAnalogModule", "EmulatedDrive",
           "MotorModel", "add_arguments", "auto_group", "main", "parse_nodes", "parse_volts",
           "run"]

DEFAULT_STEP_S: Final = 0.001
"""Physics and servo step of the emulated drives [s]."""
MAX_CATCH_UP_STEPS: Final = 50
"""Steps integrated at most per wake-up (a stalled thread does not spiral)."""
CSP_FEEDFORWARD_HOLD_S: Final = 0.05
"""A CSP velocity feed-forward older than this (no new target) decays to zero [s]."""
THREAD_JOIN_S: Final = 2.0
"""How long :meth:`DriveEmulator.stop` waits for the physics thread."""
COULOMB_SMOOTHING_RAD_S: Final = 0.05
"""Speed over which Coulomb friction rises to its full value (tanh) [rad/s]."""
SUPPORTED_MODES: Final = frozenset({int(OpMode.PROFILE_POSITION), int(OpMode.PROFILE_VELOCITY),
                                    int(OpMode.HOMING), int(OpMode.CYCLIC_SYNC_POSITION),
                                    int(OpMode.CYCLIC_SYNC_TORQUE)})
SYNC_WATCHDOG_FACTOR: Final = 1.5
SYNC_WATCHDOG_MIN_S: Final = 0.25
"""With 0x1006 set, SYNC is lost after max(1.5 × 0x1006, 0.25 s) without one: the
emulator shares a loaded host with its master, so it allows for scheduling delays."""
PROBE_S: Final = 0.15
"""Start-up probe: how long to wait for another device answering one of our node ids."""
HOMING_METHODS: Final = frozenset({17, 18, 35, 37})
"""Homing methods the emulated drive implements (limit switch negative/positive,
current position); others end in a homing error."""
NMT_OPERATIONAL: Final = 5

_STATUS_BITS: Final = {
    Cia402State.NOT_READY_TO_SWITCH_ON: 0x0000,
    Cia402State.SWITCH_ON_DISABLED: 0x0040,
    Cia402State.READY_TO_SWITCH_ON: 0x0021,
    Cia402State.SWITCHED_ON: 0x0033,
    Cia402State.OPERATION_ENABLED: 0x0037,
    Cia402State.QUICK_STOP_ACTIVE: 0x0017,
    Cia402State.FAULT_REACTION_ACTIVE: 0x001F,
    Cia402State.FAULT: 0x0008,
}
"""Statusword state coding (bit 4 voltage enabled, bit 5 quick stop not active)."""


@dataclass(frozen=True)
class MotorModel:
    """The emulated motor, its loops and limits.

    Attributes:
        counts_per_rad: position counts per motor radian (4096/rev by default).
        inertia_kg_m2: rotor plus load inertia at the shaft [kg·m²].
        viscous_nm_s: viscous friction [N·m per rad/s].
        coulomb_nm: Coulomb friction [N·m].
        rated_torque_nm: 0x6076 default [N·m].
        max_torque_permille: 0x6072 default [per mille of rated].
        velocity_bandwidth_hz: velocity PI loop bandwidth [Hz].
        position_bandwidth_hz: position P loop bandwidth [Hz].
        target_window_counts: profile position "target reached" window [counts].
        velocity_window_counts_s: profile velocity "target reached" window [counts/s].
    """

    counts_per_rad: float = 4096.0 / (2.0 * math.pi)
    inertia_kg_m2: float = 2.0e-4
    viscous_nm_s: float = 1.0e-4
    coulomb_nm: float = 0.005
    rated_torque_nm: float = 1.0
    max_torque_permille: int = 3000
    velocity_bandwidth_hz: float = 25.0
    position_bandwidth_hz: float = 5.0
    target_window_counts: float = 20.0
    velocity_window_counts_s: float = 50.0

    def __post_init__(self) -> None:
        for name in ("counts_per_rad", "inertia_kg_m2", "rated_torque_nm",
                     "velocity_bandwidth_hz", "position_bandwidth_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise RobocraneError(f"MotorModel.{name} must be > 0, got {v!r}")


def _i32(x: float) -> int:
    return ((round(x) + 0x80000000) & 0xFFFFFFFF) - 0x80000000


def _toward(x: float, target: float, step: float) -> float:
    return target if abs(target - x) <= step else x + math.copysign(step, target - x)


class _EmulatedNode:
    """A :class:`canopen.LocalNode` on the emulator's network whose synchronous
    TPDOs go out on SYNC, mapped as the master configured them by SDO."""

    def __init__(self, network: Any, node_id: int, od: Any, lock: threading.RLock) -> None:
        import canopen

        self.node_id = node_id
        self.lock = lock
        self.node = canopen.LocalNode(node_id, od)
        network.add_node(self.node)
        self.network = network
        self.node.add_read_callback(self._on_read)
        self.silent = False
        self._sync_count = 0
        self._tpdo_plan: list[tuple[int, int, list[tuple[int, int, int]]]] = []

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        return None

    def tpdo_frames(self, out: list[tuple[int, bytes]]) -> None:
        """On SYNC: append the synchronous TPDOs whose turn it is (operational only).

        The frames are built from the mapping the master configured
        (:meth:`reload_pdos` caches it as byte ranges), under the emulator's
        lock so they are one consistent snapshot; the caller sends them after
        releasing it (canopen's per-variable PDO machinery, and sending under
        the lock, held up the physics and the other threads).
        """
        if self.silent or self.node.nmt._state != NMT_OPERATIONAL:
            return
        self._sync_count += 1
        get = self.node.get_data
        for cob_id, every, entries in self._tpdo_plan:
            if self._sync_count % every:
                continue
            out.append((cob_id, b"".join(get(index, sub)[:size] for index, sub, size in entries)))

    def reload_pdos(self) -> None:
        """Take the PDO configuration the master wrote (0x1400–0x1A03)."""
        net = self.network
        for m in list(self.node.rpdo.values()):
            if m.enabled and m.cob_id:
                try:
                    net.unsubscribe(m.cob_id, m.on_message)
                except (KeyError, ValueError):
                    pass
        self.node.rpdo.read()
        self.node.tpdo.read()
        plan = []
        for m in self.node.tpdo.values():
            if not m.enabled or m.trans_type is None or not 1 <= m.trans_type <= 240:
                continue
            entries = [(v.index, v.subindex, v.length // 8) for v in m.map if v.length]
            if any(v.length % 8 for v in m.map):
                raise RobocraneError(f"node {self.node_id}: TPDO mappings must be whole bytes")
            plan.append((int(m.cob_id), int(m.trans_type), entries))
        self._tpdo_plan = plan


class EmulatedAnalogModule(_EmulatedNode):
    """A CiA 401 module with 16 analog inputs (0x6401, ±32767 for ±10 V by default).

    Tests and scripts set the input voltages with :meth:`set_volts`; the master
    (:class:`~robocrane.devices.canopen402.CanopenAnalogInputs`) maps the TPDOs.
    """

    def __init__(self, network: Any, node_id: int, lock: threading.RLock,
                 volts_per_unit: float = 10.0 / 32767.0) -> None:
        from robocrane.devices.canopen402 import CIA401_CHANNELS, cia401_object_dictionary

        super().__init__(network, node_id, cia401_object_dictionary(node_id), lock)
        self.volts_per_unit = float(volts_per_unit)
        self.volts = [0.0] * CIA401_CHANNELS

    def set_volts(self, channel: int, volts: float) -> None:
        """Input ``channel`` (0..15) reads ``volts`` [V] (clipped to the converter's range)."""
        with self.lock:
            self.volts[channel] = float(volts)

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        if index == 0x6401 and 1 <= subindex <= len(self.volts):
            with self.lock:
                v = self.volts[subindex - 1] / self.volts_per_unit
            return max(-0x7FFF, min(0x7FFF, round(v))) if math.isfinite(v) else 0
        return None


class EmulatedDrive(_EmulatedNode):
    """One emulated CiA 402 drive (a :class:`canopen.LocalNode` plus its physics).

    Created by :class:`DriveEmulator`; tests read its attributes (``state``,
    ``position``, ``velocity``, ``mode``) and use the emulator's injection methods.
    """

    def __init__(self, network: Any, node_id: int, motor: MotorModel, position: float,
                 lock: threading.RLock, od: Any = None) -> None:
        super().__init__(network, node_id, od or cia402_object_dictionary(node_id), lock)
        self.on_consumer: Any = None  # set by the emulator: subscribe a master heartbeat
        self.drop_rpdos = 0
        self.motor = motor
        self.node.add_write_callback(self._on_write)
        for m in self.node.rpdo.values():
            m.add_callback(self._on_rpdo)
        # 402 state
        self.state = Cia402State.NOT_READY_TO_SWITCH_ON
        self.controlword = 0
        self.mode = 0
        self.error_code = 0
        self.error_register = 0
        # objects
        self.target_position = 0
        self.target_velocity = 0
        self.target_torque = 0
        self.profile_velocity = 10000
        self.profile_acceleration = 100000
        self.profile_deceleration = 100000
        self.quick_stop_deceleration = 200000
        self.quick_stop_option = 2
        self.following_window = 0xFFFFFFFF
        self.following_timeout_ms = 10
        self.max_torque_pm = motor.max_torque_permille
        self.rated_torque_mnm = round(motor.rated_torque_nm * 1000.0)
        # motion
        self.position = float(position)
        self.velocity = 0.0
        self.torque = 0.0
        self.load_torque_nm = 0.0
        self.p_ref = self.position
        self.v_ref = 0.0
        self.pp_target = self.position
        self.pp_done = True
        self.ack = False
        self.csp_target = self.position
        self.csp_raw = _i32(self.position)
        self.csp_ff = 0.0
        self.csp_t = -math.inf
        self.csp_from = self.position
        self.ip_value, self.ip_index = 1, -3  # 0x60C2: 1 ms until the master writes it
        self.integrator = 0.0
        self.saturated = False
        self.ferr_since: float | None = None
        self.time_s = 0.0
        # supervision of the master (0x1016, 0x1006, 0x6007)
        self.consumer: tuple[int, float] | None = None  # (master node id, timeout s)
        self.t_master: float | None = None  # last master heartbeat (None: not yet seen)
        self.sync_period_s = 0.0
        self.t_sync: float | None = None
        self.abort_option = 1
        self.comm_events: list[tuple[float, int]] = []
        # limits, inputs, homing
        self.limit_min = -0x80000000
        self.limit_max = 0x7FFFFFFF
        self.limit_negative: float | None = None  # limit-switch positions [counts]
        self.limit_positive: float | None = None
        self.inputs = 0  # externally set 0x60FD bits (e-stop, ...)
        self.sto = False  # safe torque off: no torque, cannot enable
        self._din_prev = 0
        self.home_offset = 0
        self.homing_method = 0
        self.homing_speeds = [1000, 100]
        self.homing_accel = 100000
        self.homing_phase = ""  # "", "switch", "zero", "done", "error"
        wv = 2.0 * math.pi * motor.velocity_bandwidth_hz
        self._kp_v = motor.inertia_kg_m2 * wv
        self._ki_v = self._kp_v * wv / 5.0
        self._kp_p = 2.0 * math.pi * motor.position_bandwidth_hz

    # ---------------------------------------------------------------- status
    @property
    def limits_on(self) -> bool:
        """0x607D is set (the full INTEGER32 range, the default, means no limits)."""
        return (self.limit_min, self.limit_max) != (-0x80000000, 0x7FFFFFFF)

    @property
    def digital_inputs(self) -> int:
        """0x60FD: limit switches (from the position) and the external inputs."""
        din = self.inputs
        if self.limit_negative is not None and self.position <= self.limit_negative:
            din |= DIN_NEGATIVE_LIMIT
        if self.limit_positive is not None and self.position >= self.limit_positive:
            din |= DIN_POSITIVE_LIMIT
        return din

    @property
    def statusword(self) -> int:
        """The statusword from the state and the mode-specific bits."""
        sw = _STATUS_BITS[self.state] | 0x0200  # remote
        if self.state == Cia402State.OPERATION_ENABLED and self.mode == OpMode.HOMING:
            if self.homing_phase in ("done", "error", ""):
                sw |= SW_TARGET_REACHED
            if self.homing_phase == "done":
                sw |= SW_HOMING_ATTAINED
            if self.homing_phase == "error":
                sw |= SW_HOMING_ERROR
            return sw
        if self.state == Cia402State.OPERATION_ENABLED:
            if self._target_reached():
                sw |= SW_TARGET_REACHED
            if self.saturated:
                sw |= SW_INTERNAL_LIMIT
            if self.mode == OpMode.PROFILE_POSITION and self.ack:
                sw |= SW_SETPOINT_ACK
            if self.ferr_since is not None:
                sw |= SW_FOLLOWING_ERROR
        return sw

    def _target_reached(self) -> bool:
        m = self.motor
        halted = bool(self.controlword & CW_HALT)
        if self.mode == OpMode.PROFILE_POSITION:
            if halted:
                return self.v_ref == 0.0 and abs(self.velocity) < m.velocity_window_counts_s
            return self.pp_done and abs(self.pp_target - self.position) <= m.target_window_counts
        if self.mode == OpMode.PROFILE_VELOCITY:
            goal = 0.0 if halted else float(self.target_velocity)
            return self.v_ref == goal and abs(self.velocity - goal) <= m.velocity_window_counts_s
        return False

    # ---------------------------------------------------------------- object access
    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        with self.lock:
            if index == 0x6041:
                return self.statusword
            if index == 0x6064:
                return _i32(self.position)
            if index == 0x606C:
                return _i32(self.velocity)
            if index == 0x6077:
                return max(-0x8000, min(0x7FFF, round(
                    self.torque / (self.rated_torque_mnm / 1000.0) * 1000.0)))
            if index == 0x6061:
                return self.mode
            if index == 0x603F:
                return self.error_code
            if index == 0x1001:
                return self.error_register
            if index == 0x6062:
                return _i32(self.p_ref)
            if index == 0x60F4:
                return _i32(self.p_ref - self.position) if self.mode in (
                    OpMode.PROFILE_POSITION, OpMode.CYCLIC_SYNC_POSITION) else 0
            if index == 0x6040:
                return self.controlword
            if index == 0x6060:
                return self.mode
            if index == 0x60FD:
                return self.digital_inputs
        return None

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        value = od.decode_raw(data)
        if index == 0x1016 and subindex == 1:
            with self.lock:
                nid, ms = (int(value) >> 16) & 0x7F, int(value) & 0xFFFF
                self.consumer = (nid, ms / 1000.0) if nid and ms else None
                self.t_master = None
            if self.on_consumer is not None and self.consumer is not None:
                self.on_consumer(self.consumer[0])
            return
        if index == 0x1006:
            with self.lock:
                self.sync_period_s = int(value) * 1e-6
                self.t_sync = None
            return
        if 0x1000 <= index < 0x2000:
            return  # communication objects: stored by the LocalNode (0x1017 by its NMT)
        with self.lock:
            if index == 0x60C2:
                if subindex == 1:
                    self.ip_value = int(value)
                elif subindex == 2:
                    self.ip_index = int(value)
                return
            self._apply(index, int(value), subindex)

    @property
    def interpolation_period_s(self) -> float:
        """0x60C2: the period over which a CSP target is interpolated [s]."""
        return max(self.ip_value * 10.0 ** self.ip_index, 1e-4)

    def _apply(self, index: int, value: int, subindex: int = 0) -> None:
        if index == 0x6040:
            self._controlword(value)
        elif index == 0x6060:
            if value in SUPPORTED_MODES and value != self.mode:
                self._enter_mode(value)
        elif index == 0x607A:
            self.target_position = value
            if self.mode == OpMode.CYCLIC_SYNC_POSITION:
                # a real CSP drive interpolates linearly from where its reference
                # is to the new target over one interpolation period (0x60C2),
                # feeding that speed forward; the receipt time only starts it
                d = _i32(value - self.csp_raw)
                self.csp_raw = value
                self.csp_from = self.p_ref
                self.csp_target += d
                self.csp_ff = (self.csp_target - self.csp_from) / self.interpolation_period_s
                self.csp_t = time.monotonic()
        elif index == 0x60FF:
            self.target_velocity = value
        elif index == 0x6071:
            self.target_torque = value
        elif index == 0x6081:
            self.profile_velocity = value
        elif index == 0x6083:
            self.profile_acceleration = value
        elif index == 0x6084:
            self.profile_deceleration = value
        elif index == 0x6085:
            self.quick_stop_deceleration = value
        elif index == 0x605A:
            self.quick_stop_option = value
        elif index == 0x6065:
            self.following_window = value
        elif index == 0x6066:
            self.following_timeout_ms = value
        elif index == 0x6072:
            self.max_torque_pm = value
        elif index == 0x6076:
            self.rated_torque_mnm = max(1, value)
        elif index == 0x6007:
            self.abort_option = value
        elif index == 0x607D:
            if subindex == 1:
                self.limit_min = value
            elif subindex == 2:
                self.limit_max = value
        elif index == 0x607C:
            self.home_offset = value
        elif index == 0x6098:
            self.homing_method = value
        elif index == 0x6099 and subindex in (1, 2):
            self.homing_speeds[subindex - 1] = value
        elif index == 0x609A:
            self.homing_accel = value

    def _on_rpdo(self, pdo_map: Any) -> None:
        if self.silent or self.node.nmt._state != NMT_OPERATIONAL:
            return
        if self.drop_rpdos > 0:  # injected: frames lost on the way
            self.drop_rpdos -= 1
            return
        entries = [(v.index, v.subindex, bytes(v.get_data())) for v in pdo_map.map if v.length]
        # the mode first, then targets, then the controlword (a new set-point sees its target)
        entries.sort(key=lambda e: 0 if e[0] == 0x6060 else 2 if e[0] == 0x6040 else 1)
        for index, sub, data in entries:
            try:
                self.node.set_data(index, sub, data)
            except Exception as exc:  # a bad mapping must not kill the receive thread
                log.warning("node %d: RPDO write 0x%04X failed: %s", self.node_id, index, exc)

    # ---------------------------------------------------------------- 402 state machine
    def _controlword(self, cw: int) -> None:
        prev = self.controlword
        self.controlword = cw
        s = self.state
        if s == Cia402State.FAULT:
            if cw & CW_FAULT_RESET and not prev & CW_FAULT_RESET:
                self.error_code = 0
                self.error_register = 0
                self.state = Cia402State.SWITCH_ON_DISABLED
                self._emcy_reset()
            return
        if s in (Cia402State.FAULT_REACTION_ACTIVE, Cia402State.NOT_READY_TO_SWITCH_ON):
            return
        shutdown = cw & 0x87 == 0x06
        switch_on = cw & 0x8F == 0x07
        enable = cw & 0x8F == 0x0F
        disable_voltage = cw & 0x82 == 0x00
        quick_stop = cw & 0x86 == 0x02
        if self.sto and s != Cia402State.OPERATION_ENABLED:
            return  # safe torque off: the power stage cannot be switched on
        if s == Cia402State.SWITCH_ON_DISABLED:
            if shutdown:
                self.state = Cia402State.READY_TO_SWITCH_ON
        elif s == Cia402State.READY_TO_SWITCH_ON:
            if switch_on:
                self.state = Cia402State.SWITCHED_ON
            elif enable:
                self._enable()
            elif disable_voltage or quick_stop:
                self.state = Cia402State.SWITCH_ON_DISABLED
        elif s == Cia402State.SWITCHED_ON:
            if enable:
                self._enable()
            elif shutdown:
                self.state = Cia402State.READY_TO_SWITCH_ON
            elif disable_voltage or quick_stop:
                self.state = Cia402State.SWITCH_ON_DISABLED
        elif s == Cia402State.OPERATION_ENABLED:
            if disable_voltage:
                self.state = Cia402State.SWITCH_ON_DISABLED
            elif quick_stop:
                self.state = Cia402State.QUICK_STOP_ACTIVE
            elif shutdown:
                self.state = Cia402State.READY_TO_SWITCH_ON
            elif switch_on:
                self.state = Cia402State.SWITCHED_ON
            elif enable:
                self._setpoint_bits(prev, cw)
        elif s == Cia402State.QUICK_STOP_ACTIVE and disable_voltage:
            self.state = Cia402State.SWITCH_ON_DISABLED

    def _enable(self) -> None:
        self.state = Cia402State.OPERATION_ENABLED
        self.integrator = 0.0
        self._enter_mode(self.mode)

    def _enter_mode(self, mode: int) -> None:
        """Bumpless start of a mode from the current position and speed."""
        self.mode = mode
        self.p_ref = self.position
        self.v_ref = self.velocity if mode == OpMode.PROFILE_VELOCITY else 0.0
        self.pp_target = self.position
        self.pp_done = True
        self.ack = False
        self.csp_target = self.position
        self.csp_raw = _i32(self.position)
        self.csp_from = self.position
        self.csp_ff = 0.0
        self.csp_t = -math.inf
        self.ferr_since = None
        self.homing_phase = ""
        if mode == OpMode.PROFILE_POSITION and self.velocity != 0.0:
            self.v_ref = self.velocity  # decelerate from the current speed to a hold

    def _setpoint_bits(self, prev: int, cw: int) -> None:
        if self.mode == OpMode.HOMING:
            if cw & CW_NEW_SETPOINT and not prev & CW_NEW_SETPOINT:
                self._start_homing()
            return
        if self.mode != OpMode.PROFILE_POSITION:
            return
        if cw & CW_NEW_SETPOINT and not prev & CW_NEW_SETPOINT:
            target = float(self.position + _i32(self.target_position - _i32(self.position)))
            if self.limits_on:
                target = min(max(target, float(self.limit_min)), float(self.limit_max))
            if self.pp_done or cw & 0x20:  # idle, or change set immediately
                self.pp_target = target
                self.pp_done = False
            self.ack = True
        elif not cw & CW_NEW_SETPOINT:
            self.ack = False

    # ---------------------------------------------------------------- homing
    def _start_homing(self) -> None:
        m = self.homing_method
        if m not in HOMING_METHODS:
            self.homing_phase = "error"
        elif m in (35, 37):
            self._homed()
        else:
            self.homing_phase = "switch"

    def _homed(self) -> None:
        """The reference mark: the position becomes the home offset (0x607C)."""
        self.position = float(self.home_offset)
        self.p_ref = self.position
        self.v_ref = 0.0
        self.pp_target = self.position
        self.csp_target = self.position
        self.csp_raw = _i32(self.position)
        self.homing_phase = "done"

    def _homing_velocity(self, dt: float) -> float:
        """The speed command of homing on a limit switch (methods 17 and 18)."""
        toward = -1.0 if self.homing_method == 17 else 1.0
        switch = DIN_NEGATIVE_LIMIT if self.homing_method == 17 else DIN_POSITIVE_LIMIT
        on = bool(self.digital_inputs & switch)
        if self.homing_phase == "switch":
            goal = toward * self.homing_speeds[0]
            if on:
                self.homing_phase = "zero"
        elif self.homing_phase == "zero":
            goal = -toward * self.homing_speeds[1]
            if not on:  # the switch's edge: the reference mark
                self._homed()
                return 0.0
        else:
            goal = 0.0
        self.v_ref = _toward(self.v_ref, goal, max(self.homing_accel, 1) * dt)
        return self.v_ref

    # ---------------------------------------------------------------- supervision
    def supervise(self, now: float) -> None:
        """The drive's own supervision of its master: consumer heartbeat (0x1016) and
        SYNC (0x1006); on a loss it sends an EMCY and acts on 0x6007 (lock held)."""
        if self.node.nmt._state not in (NMT_OPERATIONAL, 127):
            return
        if self.consumer is not None and self.t_master is not None and (
                now - self.t_master > self.consumer[1]):
            self.t_master = None  # (monitoring restarts with the next heartbeat)
            self._lost_master(now, HEARTBEAT_ERROR_CODE)
        if self.node.nmt._state != NMT_OPERATIONAL:
            self.t_sync = None  # SYNC matters in operational only (re-armed by the next one)
        elif self.sync_period_s > 0 and self.t_sync is not None and (
                now - self.t_sync > max(SYNC_WATCHDOG_FACTOR * self.sync_period_s,
                                        SYNC_WATCHDOG_MIN_S)):
            self.t_sync = None
            self._lost_master(now, SYNC_ERROR_CODE)
        din = self.digital_inputs
        rising = din & ~self._din_prev
        self._din_prev = din
        if (rising & (DIN_NEGATIVE_LIMIT | DIN_POSITIVE_LIMIT) and self.mode != OpMode.HOMING
                and self.state == Cia402State.OPERATION_ENABLED):
            self.state = Cia402State.QUICK_STOP_ACTIVE  # a limit switch: quick stop

    def _lost_master(self, now: float, code: int) -> None:
        self.comm_events.append((now, code))
        self.error_register |= 0x01 | 0x10
        if not self.silent:
            try:
                self.node.emcy.send(code, self.error_register)
            except Exception as exc:
                log.warning("node %d: EMCY send failed: %s", self.node_id, exc)
        action = self.abort_option
        if action == 1:
            self.fault(code)
        elif self.state == Cia402State.OPERATION_ENABLED:
            if action == 2:
                self.state = Cia402State.SWITCH_ON_DISABLED  # power off, brake on
            elif action == 3:
                self.state = Cia402State.QUICK_STOP_ACTIVE

    # ---------------------------------------------------------------- faults
    def fault(self, code: int) -> None:
        """Enter the fault state with error ``code`` (0x603F) and send an EMCY."""
        if self.state == Cia402State.FAULT:
            return
        self.state = Cia402State.FAULT
        self.error_code = code & 0xFFFF
        self.error_register = 0x01 | ERROR_REGISTER_BITS.get(code >> 12, 0)
        self.ferr_since = None
        if not self.silent:
            try:
                self.node.emcy.send(self.error_code, self.error_register)
            except Exception as exc:
                log.warning("node %d: EMCY send failed: %s", self.node_id, exc)

    def _emcy_reset(self) -> None:
        if not self.silent:
            try:
                self.node.emcy.reset()
            except Exception as exc:
                log.warning("node %d: EMCY reset failed: %s", self.node_id, exc)

    # ---------------------------------------------------------------- physics
    def step(self, dt: float) -> None:
        """Advance the drive by ``dt`` seconds (lock held by the caller)."""
        self.time_s += dt
        m = self.motor
        cpr = m.counts_per_rad
        if self.sto and self.state in (Cia402State.OPERATION_ENABLED,
                                       Cia402State.QUICK_STOP_ACTIVE):
            self.state = Cia402State.SWITCH_ON_DISABLED  # torque off at once, brake on
        s = self.state
        if s not in (Cia402State.OPERATION_ENABLED, Cia402State.QUICK_STOP_ACTIVE):
            # brake holds the drum, motor torque off
            self.velocity = 0.0
            self.torque = 0.0
            self.saturated = False
            self.p_ref = self.position
            return
        halted = bool(self.controlword & CW_HALT)
        v_cmd = 0.0
        v_ref_before = self.v_ref
        torque_cmd: float | None = None
        position_loop = False
        feedforward = False
        if s == Cia402State.QUICK_STOP_ACTIVE:
            self.v_ref = _toward(self.v_ref, 0.0, self.quick_stop_deceleration * dt)
            v_cmd = self.v_ref
            if self.v_ref == 0.0 and abs(self.velocity) < m.velocity_window_counts_s:
                self.state = Cia402State.SWITCH_ON_DISABLED
        elif self.mode == OpMode.PROFILE_POSITION:
            if halted:
                self.v_ref = _toward(self.v_ref, 0.0, self.profile_deceleration * dt)
                self.p_ref += self.v_ref * dt
            elif not self.pp_done:
                self._profile(dt)
            else:
                self.v_ref = _toward(self.v_ref, 0.0, self.profile_deceleration * dt)
                self.p_ref += self.v_ref * dt
            v_cmd = self.v_ref
            position_loop = True
            feedforward = True
        elif self.mode == OpMode.HOMING:
            v_cmd = self._homing_velocity(dt)
            self.p_ref = self.position
        elif self.mode == OpMode.PROFILE_VELOCITY:
            goal = 0.0 if halted else float(self.target_velocity)
            if self.limits_on and goal != 0.0:  # stop at a software position limit
                dec = float(max(self.profile_deceleration, 1))
                room = (self.limit_max - self.position if goal > 0
                        else self.position - self.limit_min)
                if room <= self.v_ref * self.v_ref / (2.0 * dec) + abs(self.v_ref) * dt:
                    goal = 0.0
            speeding_up = abs(goal) > abs(self.v_ref) and goal * self.v_ref >= 0.0
            rate = self.profile_acceleration if speeding_up else self.profile_deceleration
            self.v_ref = _toward(self.v_ref, goal, rate * dt)
            v_cmd = self.v_ref
            self.p_ref = self.position
            feedforward = True
        elif self.mode == OpMode.CYCLIC_SYNC_POSITION:
            frac = (time.monotonic() - self.csp_t) / self.interpolation_period_s
            if frac >= 1.0:
                self.p_ref = self.csp_target
            else:
                self.p_ref = self.csp_from + (self.csp_target - self.csp_from) * max(frac, 0.0)
                v_cmd = self.csp_ff
            if self.limits_on and not self.limit_min <= self.p_ref <= self.limit_max:
                self.p_ref = min(max(self.p_ref, float(self.limit_min)), float(self.limit_max))
                v_cmd = 0.0
            position_loop = True
        elif self.mode == OpMode.CYCLIC_SYNC_TORQUE:
            torque_cmd = self.target_torque / 1000.0 * self.rated_torque_mnm / 1000.0
            self.p_ref = self.position
        limit = self.max_torque_pm / 1000.0 * self.rated_torque_mnm / 1000.0
        if torque_cmd is None:
            if position_loop:
                v_cmd += self._kp_p * (self.p_ref - self.position)
            err = (v_cmd - self.velocity) / cpr
            torque_cmd = self._kp_v * err + self.integrator
            if feedforward:  # inertia feed-forward of the profile's acceleration
                torque_cmd += m.inertia_kg_m2 * (self.v_ref - v_ref_before) / (dt * cpr)
            if abs(torque_cmd) < limit:
                self.integrator += self._ki_v * err * dt
        self.saturated = abs(torque_cmd) > limit
        tau = max(-limit, min(limit, torque_cmd))
        self.torque = tau
        omega = self.velocity / cpr
        friction = (m.coulomb_nm * math.tanh(omega / COULOMB_SMOOTHING_RAD_S)
                    + m.viscous_nm_s * omega)
        alpha = (tau - friction - self.load_torque_nm) / m.inertia_kg_m2
        self.velocity += alpha * cpr * dt
        self.position += self.velocity * dt
        if position_loop and self.following_window != 0xFFFFFFFF:
            if abs(self.p_ref - self.position) > self.following_window:
                if self.ferr_since is None:
                    self.ferr_since = self.time_s
                elif self.time_s - self.ferr_since > self.following_timeout_ms / 1000.0:
                    self.fault(0x8611)
            else:
                self.ferr_since = None

    def _profile(self, dt: float) -> None:
        """Trapezoidal profile of the reference toward ``pp_target``."""
        d = self.pp_target - self.p_ref
        vmax = float(max(self.profile_velocity, 1))
        acc = float(max(self.profile_acceleration, 1))
        dec = float(max(self.profile_deceleration, 1))
        if abs(d) < 1e-6 and abs(self.v_ref) <= dec * dt:
            self.p_ref, self.v_ref, self.pp_done = self.pp_target, 0.0, True
            return
        v_allowed = math.sqrt(2.0 * dec * abs(d))
        v_des = math.copysign(min(vmax, v_allowed), d)
        v = self.v_ref
        speeding_up = abs(v_des) > abs(v) and v_des * v >= 0.0
        v = _toward(v, v_des, (acc if speeding_up else dec) * dt)
        p = self.p_ref + v * dt
        if (self.pp_target - p) * d <= 0.0:  # crossed or reached the target
            p, v, self.pp_done = self.pp_target, 0.0, True
        self.p_ref, self.v_ref = p, v


class DriveEmulator:
    """CiA 402 drives on a CAN bus, stepped in a background thread.

    Args:
        node_ids: the drives' node ids.
        interface, channel: python-can bus (``"virtual"`` and any name in tests).
        bitrate: bit rate for real interfaces [bit/s].
        motor: one :class:`MotorModel` for all, or one per node.
        positions: initial positions [counts] per node (default 0).
        step_s: physics step [s].
        analog_node: node id of an emulated CiA 401 analog input module on the
            same bus (:attr:`analog`), or None.
        analog_volts: initial input voltages of that module, channel → V.
        eds: an EDS/DCF file whose object dictionary the drives serve (None: the
            built-in CiA 402 dictionary).
        probe: before joining, ask the bus whether any of our node ids already
            answers (a stale emulator on a shared group) and refuse if one does.

    Use as a context manager, or :meth:`start` / :meth:`stop`.
    """

    def __init__(self, node_ids: Iterable[int] = range(1, 7), *, interface: str = "virtual",
                 channel: str = "robocrane-can", bitrate: int | None = None,
                 motor: MotorModel | Sequence[MotorModel] = MotorModel(),
                 positions: Sequence[float] | None = None, step_s: float = DEFAULT_STEP_S,
                 analog_node: int | None = None, analog_volts: dict[int, float] | None = None,
                 eds: str | None = None, probe: bool = False) -> None:
        self.node_ids = tuple(int(i) for i in node_ids)
        if analog_node is not None and (analog_node in self.node_ids
                                        or not 1 <= int(analog_node) <= 127):
            raise RobocraneError(f"analog_node must be 1..127 and not a drive's, got "
                                 f"{analog_node}")
        self.analog_node = None if analog_node is None else int(analog_node)
        self.analog: EmulatedAnalogModule | None = None
        if not self.node_ids or len(set(self.node_ids)) != len(self.node_ids) or not all(
                1 <= i <= 127 for i in self.node_ids):
            raise RobocraneError(f"node ids must be distinct, 1..127, got {self.node_ids}")
        motors = [motor] * len(self.node_ids) if isinstance(motor, MotorModel) else list(motor)
        pos = [0.0] * len(self.node_ids) if positions is None else [float(p) for p in positions]
        if len(motors) != len(self.node_ids) or len(pos) != len(self.node_ids):
            raise RobocraneError("need one motor model and one position per node id")
        if not (math.isfinite(step_s) and 0 < step_s <= 0.01):
            raise RobocraneError(f"step_s must be in (0, 0.01] s, got {step_s}")
        self.interface, self.channel, self.bitrate = interface, channel, bitrate
        self.analog_volts = dict(analog_volts or {})
        if not all(0 <= int(c) < 16 and math.isfinite(v) for c, v in self.analog_volts.items()):
            raise RobocraneError(f"analog_volts: channels 0..15 and finite volts, got "
                                 f"{self.analog_volts}")
        self.eds = eds
        self.probe = probe
        self._masters: set[int] = set()
        self.step_s = float(step_s)
        self._motors, self._positions = motors, pos
        self.lock = threading.RLock()
        self.network: Any = None
        self.drives: dict[int, EmulatedDrive] = {}
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def __getitem__(self, node_id: int) -> EmulatedDrive:
        return self.drives[node_id]

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> DriveEmulator:
        """Connect to the bus, power the drives up (boot-up, pre-operational) and
        start the physics thread; returns self."""
        if self.network is not None:
            return self
        self.network = open_network(self.interface, self.channel, self.bitrate)
        try:
            if self.probe:
                self._probe()
            for nid, motor, pos in zip(self.node_ids, self._motors, self._positions,
                                       strict=True):
                od = None
                if self.eds is not None:
                    from canopen.objectdictionary import import_od

                    try:
                        od = import_od(self.eds, nid)
                    except Exception as exc:  # a broken file: one line, not a traceback
                        first = (str(exc).splitlines() or [type(exc).__name__])[0]
                        raise RobocraneError(f"--eds {self.eds}: cannot read it as an EDS "
                                             f"({first})") from None
                d = EmulatedDrive(self.network, nid, motor, pos, self.lock, od)
                d.on_consumer = self._consume
                self.drives[nid] = d
        except BaseException:
            self.network.disconnect()
            self.network = None
            raise
        if self.analog_node is not None:
            self.analog = EmulatedAnalogModule(self.network, self.analog_node, self.lock)
            for ch, v in self.analog_volts.items():
                self.analog.set_volts(int(ch), float(v))
            self.analog.node.nmt.send_command(0x80)  # boot to pre-operational
        self.network.subscribe(0x80, self._on_sync)
        self.network.subscribe(0, self._on_nmt)
        for d in self.drives.values():
            self._boot(d)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="drive-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the physics thread and the heartbeats; disconnect from the bus."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(THREAD_JOIN_S)
            self._thread = None
        if self.network is not None:
            for d in self.drives.values():
                d.node.nmt.stop_heartbeat()
            try:
                self.network.disconnect()
            except Exception as exc:
                log.warning("drive emulator disconnect: %s", exc)
            self.network = None

    def _probe(self) -> None:
        """Refuse to join a bus where one of our node ids already answers an SDO request."""
        ids = [*self.node_ids, *(() if self.analog_node is None else (self.analog_node,))]
        heard: set[int] = set()

        def answer(can_id: int, data: bytearray, timestamp: float) -> None:
            heard.add(can_id - 0x580)

        for nid in ids:
            self.network.subscribe(0x580 + nid, answer)
        try:
            for nid in ids:  # SDO upload request of 0x1000:00
                self.network.send_message(0x600 + nid, b"\x40\x00\x10\x00\x00\x00\x00\x00")
            time.sleep(PROBE_S)
        finally:
            for nid in ids:
                self.network.unsubscribe(0x580 + nid, answer)
        if heard:
            raise RobocraneError(
                f"node ids {sorted(heard)} already answer on {self.interface}:{self.channel} "
                "(a stale drive emulator?): stop it, or use another channel (with "
                "udp_multicast, a group of your own: --channel auto)")

    def _consume(self, master_id: int) -> None:
        """Listen to master ``master_id``'s heartbeat (a drive's 0x1016 names it)."""
        if master_id in self._masters or self.network is None:
            return
        self._masters.add(master_id)
        self.network.subscribe(0x700 + master_id, self._on_master_heartbeat)

    def _on_master_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        master = can_id - 0x700
        now = time.monotonic()
        with self.lock:
            for d in self.drives.values():
                if d.consumer is not None and d.consumer[0] == master and not d.silent:
                    d.t_master = now

    def __enter__(self) -> DriveEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _boot(self, d: EmulatedDrive) -> None:
        with self.lock:
            d.state = Cia402State.SWITCH_ON_DISABLED
            d.controlword = 0
        d.node.nmt.send_command(0x81)  # initialising: boot-up message
        d.node.nmt.send_command(0x80)  # pre-operational: heartbeat from 0x1017

    def _on_nmt(self, can_id: int, data: bytes, timestamp: float) -> None:
        if len(data) < 2:
            return
        cmd, nid = data[0], data[1]
        for d in self.drives.values():
            if nid not in (0, d.node_id) or d.silent:
                continue
            if cmd in (0x81, 0x82):
                if cmd == 0x81:
                    with self.lock:
                        d.error_code = d.error_register = 0
                self._boot(d)
            elif cmd == 0x01:
                d.reload_pdos()
        a = self.analog
        if a is not None and nid in (0, a.node_id) and cmd == 0x01:
            a.reload_pdos()

    def _on_sync(self, can_id: int, data: bytes, timestamp: float) -> None:
        frames: list[tuple[int, bytes]] = []
        now = time.monotonic()
        with self.lock:
            for d in self.drives.values():
                if not d.silent:
                    d.t_sync = now
                d.tpdo_frames(frames)
            if self.analog is not None:
                self.analog.tpdo_frames(frames)
        send = self.network.send_message
        for cob_id, payload in frames:
            send(cob_id, payload)

    def _run(self) -> None:
        step = self.step_s
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            n = int((now - last) / step)
            if n > 0:
                n_run = min(n, MAX_CATCH_UP_STEPS)
                with self.lock:
                    for _ in range(n_run):
                        for d in self.drives.values():
                            d.step(step)
                    for d in self.drives.values():
                        d.supervise(now)
                last = now if n > n_run else last + n * step
            time.sleep(max(0.0, last + step - time.monotonic()))

    # ---------------------------------------------------------------- injection
    def inject_fault(self, node_id: int, code: int = 0x2310) -> None:
        """Fault drive ``node_id`` with error ``code`` (0x603F, EMCY); default over-current."""
        with self.lock:
            self.drives[node_id].fault(code)

    def drop_heartbeat(self, node_id: int) -> None:
        """Stop the heartbeat of ``node_id`` (the drive otherwise keeps working)."""
        self.drives[node_id].node.nmt.stop_heartbeat()

    def restore_heartbeat(self, node_id: int) -> None:
        """Restart the heartbeat of ``node_id`` at its 0x1017 period."""
        node = self.drives[node_id].node
        node.nmt.start_heartbeat(int.from_bytes(node.get_data(0x1017, 0), "little"))

    def silence(self, node_id: int, silent: bool = True) -> None:
        """Take ``node_id`` off the bus (no heartbeat, PDOs, EMCY) or put it back."""
        d = self.drives[node_id]
        d.silent = silent
        if silent:
            d.node.nmt.stop_heartbeat()
        else:
            self.restore_heartbeat(node_id)

    def drop_rpdos(self, node_id: int, n: int = 1) -> None:
        """Lose the next ``n`` RPDOs to ``node_id`` (a frame dropped on a loaded host)."""
        with self.lock:
            self.drives[node_id].drop_rpdos = int(n)

    def set_input(self, node_id: int, bit: int, active: bool = True) -> None:
        """Set (or clear) digital input ``bit`` of 0x60FD on ``node_id`` (an e-stop wired
        to the drive, a home switch, ...)."""
        with self.lock:
            d = self.drives[node_id]
            d.inputs = d.inputs | (1 << bit) if active else d.inputs & ~(1 << bit)

    def estop(self, active: bool = True, *, bit: int = 3, sto: bool = True,
              nodes: Iterable[int] | None = None) -> None:
        """Press (or release) an emergency stop wired to the drives' input ``bit``
        (default 3, CiA 402's interlock); with ``sto`` the drives also lose torque at
        once (safe torque off: brake on, cannot enable while pressed)."""
        with self.lock:
            for nid in self.node_ids if nodes is None else nodes:
                d = self.drives[nid]
                d.inputs = d.inputs | (1 << bit) if active else d.inputs & ~(1 << bit)
                d.sto = bool(active and sto)

    def set_limit_switches(self, node_id: int, negative: float | None = None,
                           positive: float | None = None) -> None:
        """Place the limit switches of ``node_id`` at these positions [drive counts]: the
        negative switch is active at or below ``negative``, the positive at or above."""
        with self.lock:
            d = self.drives[node_id]
            d.limit_negative = None if negative is None else float(negative)
            d.limit_positive = None if positive is None else float(positive)

    def set_analog_volts(self, channel: int, volts: float) -> None:
        """Input ``channel`` (0..15) of the CiA 401 module reads ``volts`` [V]."""
        if self.analog is None:
            raise RobocraneError("this emulator has no analog module (analog_node)")
        self.analog.set_volts(int(channel), float(volts))

    def set_load_torque(self, node_id: int, torque_nm: float) -> None:
        """External load torque on the shaft of ``node_id`` [N·m] (opposes positive motion)."""
        with self.lock:
            self.drives[node_id].load_torque_nm = float(torque_nm)


def parse_nodes(text: str) -> tuple[int, ...]:
    """Node ids from ``"1..6"``, ``"1-6"`` or ``"11,12,13"``.

    Raises:
        RobocraneError: not a range or list of ids 1..127.
    """
    try:
        out: list[int] = []
        for part in text.split(","):
            part = part.strip()
            for sep in ("..", "-"):
                if sep in part:
                    a, b = part.split(sep, 1)
                    out.extend(range(int(a), int(b) + 1))
                    break
            else:
                out.append(int(part))
    except ValueError:
        raise RobocraneError(f"--nodes: expected a range like 1..6 or a list like 1,2,3, "
                             f"got {text!r}") from None
    if not out or len(set(out)) != len(out) or not all(1 <= i <= 127 for i in out):
        raise RobocraneError(f"--nodes: node ids must be distinct and 1..127, got {text!r}")
    return tuple(out)


def parse_volts(text: str) -> dict[int, float]:
    """Analog inputs from ``"1..6=1.2,0=0.05"`` (channels or ranges = volts).

    Raises:
        RobocraneError: not a list of ``CHANNELS=VOLTS`` with channels 0..15.
    """
    out: dict[int, float] = {}
    try:
        for part in filter(None, (p.strip() for p in text.split(","))):
            chans, volts = part.split("=", 1)
            v = float(volts)
            lo, _, hi = chans.strip().replace("-", "..").partition("..")
            for ch in range(int(lo), int(hi or lo) + 1):
                out[ch] = v
    except ValueError:
        raise RobocraneError(f"--analog: expected CHANNELS=VOLTS items like 1..6=1.2,0=0, got "
                             f"{text!r}") from None
    if not all(0 <= c <= 15 and math.isfinite(v) for c, v in out.items()):
        raise RobocraneError(f"--analog: channels are 0..15 and volts finite, got {text!r}")
    return out


def auto_group() -> str:
    """A random IPv4 multicast group and port ``GROUP:PORT`` for a run of its own
    (``--channel auto``): the port is what keeps python-can's udp_multicast runs apart."""
    import secrets

    return (f"239.{secrets.randbelow(256)}.{secrets.randbelow(256)}.{1 + secrets.randbelow(254)}"
            f":{40000 + secrets.randbelow(20000)}")


def run(node_ids: Sequence[int], interface: str, channel: str, bitrate: int | None = None,
        duration_s: float | None = None, out: Any = None,
        analog_node: int | None = None, analog_volts: dict[int, float] | None = None,
        eds: str | None = None, probe: bool = True) -> int:
    """Run an emulator until Ctrl-C, SIGTERM (or ``duration_s``); prints where it is first."""
    import signal
    import sys

    stream = sys.stdout if out is None else out
    if channel == "auto":
        if interface != "udp_multicast":
            raise RobocraneError("--channel auto picks a udp_multicast group: use it with "
                                 "--interface udp_multicast")
        channel = auto_group()

    def terminate(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        return _run(node_ids, interface, channel, bitrate, duration_s, stream, analog_node,
                    analog_volts, eds, probe)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run(node_ids: Sequence[int], interface: str, channel: str, bitrate: int | None,
         duration_s: float | None, stream: Any, analog_node: int | None,
         analog_volts: dict[int, float] | None, eds: str | None, probe: bool) -> int:
    with DriveEmulator(node_ids, interface=interface, channel=channel, bitrate=bitrate,
                       analog_node=analog_node, analog_volts=analog_volts, eds=eds,
                       probe=probe) as emu:
        extra = "" if analog_node is None else f", CiA 401 analog inputs on node {analog_node}"
        print(f"CiA 402 drive emulator: nodes {','.join(map(str, emu.node_ids))} on "
              f"{interface}:{channel}{extra}", file=stream, flush=True)
        t_end = math.inf if duration_s is None else time.monotonic() + duration_s
        try:
            while time.monotonic() < t_end:
                time.sleep(min(0.1, max(0.0, t_end - time.monotonic())))
        except KeyboardInterrupt:
            pass
    return 0


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The emulator's command-line options (shared by ``main`` and ``robocrane devices``)."""
    ap.add_argument("--interface", default="socketcan",
                    help="python-can interface: socketcan (vcan0, can0) or udp_multicast")
    ap.add_argument("--channel", required=True,
                    help="bus channel: vcan0, or a multicast group (auto: a random one)")
    ap.add_argument("--nodes", default="1..6", help="node ids: 1..6 or 11,12,13")
    ap.add_argument("--bitrate", type=int, default=None)
    ap.add_argument("--duration", type=float, default=None, help="seconds to run (default: ever)")
    ap.add_argument("--analog-node", type=int, default=None,
                    help="also emulate a CiA 401 analog input module at this node id")
    ap.add_argument("--analog", default="", metavar="CH=V,...",
                    help="its input voltages, e.g. 1..6=0.9,0=0 (default all 0 V)")
    ap.add_argument("--eds", default=None, help="serve the object dictionary of this EDS")
    ap.add_argument("--no-probe", action="store_true",
                    help="join even if the node ids already answer on the bus")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m robocrane.devices.drive_emulator --channel vcan0 --nodes 1..6``."""
    ap = argparse.ArgumentParser(prog="drive-emulator",
                                 description="Emulate CiA 402 servo drives on a CAN bus.")
    add_arguments(ap)
    args = ap.parse_args(argv)
    return run(parse_nodes(args.nodes), args.interface, args.channel, args.bitrate, args.duration,
               analog_node=args.analog_node, analog_volts=parse_volts(args.analog),
               eds=args.eds, probe=not args.no_probe)


if __name__ == "__main__":
    raise SystemExit(main())
