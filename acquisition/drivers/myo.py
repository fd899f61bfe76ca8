"""MYO armband driver over Bluetooth LE with ``bleak`` (Linux/BlueZ, macOS, Windows).

No dongle, no Myo Connect: the armband's GATT protocol (``myohw.h``, see ``myo_protocol``) is
spoken directly. On connect the driver reads firmware, info and battery, keeps the armband
awake (sleep mode *never sleep*), subscribes to the four EMG characteristics and the IMU
characteristic and sets the mode to raw (unfiltered) 200 Hz EMG + IMU data, classifier off.

The armband numbers nothing; the only sequence information is which of the four EMG
characteristics a packet came on (they are notified round-robin). :func:`infer_lost` combines
that index with the host time since the previous packet to count lost notifications exactly for
short gaps and to within a few packets for long ones. When the link drops the driver reconnects
by itself (with back-off), sets the modes again and records the gap as an event.

bleak is asyncio; the recorder is threads. The driver runs its own event loop on a thread and
hands packets over bounded ``queue.Queue``\\s (oldest dropped and counted when full).
``client_factory`` (default ``bleak.BleakClient``) and ``scanner`` (default
``bleak.BleakScanner``) are the only seams: tests pass the fake armband of
``acquisition.emulators.myo_ble`` there.
"""

from __future__ import annotations

import asyncio
import collections
import dataclasses
import logging
import math
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from acquisition.devices.base import (
    MOTOR_IN_IMU,
    VIBRATE,
    BiosignalSource,
    DeviceError,
    DeviceStats,
    EmgPacket,
    ImuPacket,
    drain,
    host_now_ns,
)
from acquisition.devices.health import BatteryWatch
from acquisition.devices.status import Finding, Status
from acquisition.devices.types.myo import MyoConfig
from acquisition.sync.counters import lost_between
from dataset.clock_model import Gap

from . import myo_protocol as mp
from .ringqueue import DropOldestQueue

log = logging.getLogger(__name__)
EMG_PERIOD_NS = int(1e9 * mp.EMG_SAMPLES_PER_PACKET / mp.EMG_RATE_HZ)  # 10 ms per packet
IMU_PERIOD_NS = int(1e9 / mp.IMU_RATE_HZ)  # 20 ms


def infer_lost(prev_char: int | None, char: int, elapsed_ns: int, period_ns: int = EMG_PERIOD_NS) -> int:
    """EMG notifications lost between two received ones: the round-robin index says
    ``lost = char - prev_char - 1 (mod 4)``, host time says roughly ``elapsed / period - 1``;
    :func:`acquisition.sync.counters.lost_between` takes the count with the right residue
    nearest the time estimate (gaps under 4 are exact)."""
    if prev_char is None:
        return 0
    return lost_between(elapsed_ns, period_ns, modulus=4, residue=char - prev_char - 1)


HOLD_PACKETS = 6  # packets held back to tell a delivery stall from a lost round of four
# a host stall's backlog is handed over at once (receipts microseconds apart): the packets of
# one clump say nothing about lateness, so the hold lasts until the clump is over (the same
# rule as acquisition.sync.numbering's deliveries), at most this many packets (~5 s)
CLUMP_NS = 250_000
MAX_HOLD_PACKETS = 512
ENVELOPE_PACKETS = 256  # schedule window (~2.5 s: clock drift is negligible over it)


def rounds_lost(min_lateness_ns: float, period_ns: int = EMG_PERIOD_NS) -> int:
    """Whole rounds of four lost, from how late the held packets are against the schedule.

    ``min_lateness_ns`` is the smallest (receipt - scheduled time) of the packets held after an
    ambiguous gap, counted as if no round was lost. After a delivery stall the backlog catches
    up and some packet is nearly on time again (lateness ~0); after a lost round every packet
    stays 4 periods "late". Anything under 2 periods of delivery delay counts as on time.
    """
    return max(0, math.floor((min_lateness_ns / period_ns + 2) / 4))


def _char_missing(exc: BaseException) -> bool:
    """bleak's "Characteristic ... was not found" (or BlueZ's equivalent)."""
    text = str(exc).lower()
    return "not found" in text or "no such characteristic" in text or "not readable" in text


def _bluetooth_unavailable(exc: BaseException) -> bool:
    """No usable adapter or no BlueZ: what bleak raises before it talks to any device."""
    text = f"{type(exc).__name__} {exc}".lower()
    return isinstance(exc, FileNotFoundError | PermissionError) or any(
        s in text for s in ("no bluetooth adapter", "bluetooth adapter", "serviceunknown",
                            "org.bluez was not provided", "org.bluez.error.notready",
                            "bluetooth device is turned off", "no such file", "adapter")
    )


class MyoArmband(BiosignalSource):
    """A :class:`BiosignalSource` for one MYO; see the module docstring."""

    capabilities = frozenset({VIBRATE, MOTOR_IN_IMU})  # its accelerometer feels its own motor

    def __init__(self, config: MyoConfig | None = None, client_factory: Callable[..., Any] | None = None,
                 scanner: Any = None, clock: Callable[[], int] = host_now_ns,
                 host_reader: Callable[[str], Any] | None = None):
        """``clock`` stamps every packet (the host clock; a test may replay recorded timings).
        ``host_reader`` is an async ``address -> {"battery_percent", "rssi_dbm"}``: what the host
        stack knows of the armband, asked when GATT hides the battery and for the signal
        (default: BlueZ's ``org.bluez.Battery1`` and ``Device1.RSSI``, see ``bluez_battery``)."""
        self.config = config or MyoConfig()
        self._clock = clock
        self.name = self.config.name
        self._client_factory = client_factory
        self._scanner = scanner
        self._emg: DropOldestQueue[EmgPacket] = DropOldestQueue(self.config.queue_size)
        self._imu: DropOldestQueue[ImuPacket] = DropOldestQueue(max(16, self.config.queue_size // 2))
        self._events: queue.Queue[dict[str, Any]] = queue.Queue()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._client = None
        self._address: str | None = self.config.address or None
        self._closing = False
        self._stats = DeviceStats()
        self._stats.extra.update(lost_emg=0, lost_imu=0)
        self._gaps: list[Gap] = []
        self._info: dict[str, str] = {}
        self._reconnect_task: asyncio.Task | None = None
        self._connected_evt = threading.Event()
        self._open = False
        self.error: str | None = None
        self._after_reconnect: dict[str, bool] = {}
        self._hold: list = []  # EMG packets whose loss count waits for the next few
        self._hold_meta = (0, 0, 0)
        self._hold_timer = None
        self._env: collections.deque = collections.deque()  # (seq, receipt - seq * period)
        self._dropped_ns = 0
        self._host_reader = host_reader
        c = self.config
        self._battery = BatteryWatch(self.name, c.battery_poll_s, c.battery_warn_percent, c.battery_critical_percent)
        self._battery_task: asyncio.Task | None = None
        self._first_emg = threading.Event()
        self._reset_sequence()

    def _reset_sequence(self) -> None:
        self._prev_char: int | None = None
        self._prev_emg_ns: int | None = None
        self._prev_imu_ns: int | None = None
        self._emg_seq = -1
        self._imu_seq = -1

    # -- loop thread ------------------------------------------------------------------
    def _run_loop(self, ready: threading.Event) -> None:
        self._loop = asyncio.new_event_loop()
        asyncio.set_event_loop(self._loop)
        ready.set()
        self._loop.run_forever()
        self._loop.close()

    def _call(self, coro, timeout: float):
        fut = asyncio.run_coroutine_threadsafe(coro, self._loop)
        try:
            return fut.result(timeout)
        except TimeoutError:
            fut.cancel()
            raise DeviceError(
                f"MYO {self.name!r}: no answer within {timeout:g} s. Wake the armband (move it "
                "or plug it in briefly), keep it within a few metres, and retry."
            ) from None

    # -- connection -------------------------------------------------------------------
    def connect(self) -> None:
        if self.is_connected:
            return
        self._closing = False
        if self._thread is None:
            ready = threading.Event()
            self._thread = threading.Thread(target=self._run_loop, args=(ready,),
                                            name=f"myo-{self.name}", daemon=True)
            self._thread.start()
            ready.wait(5)
        self.error = None
        try:
            self._call(self._connect_once(), self.config.scan_timeout_s + self.config.connect_timeout_s + 5)
            self._open = True
            if self._battery.every_s > 0 and self._battery_task is None:
                self._battery_task = asyncio.run_coroutine_threadsafe(self._start_polling(), self._loop).result(5)
        except DeviceError:
            self._shutdown_loop()
            raise
        except Exception as exc:
            self._shutdown_loop()
            if _bluetooth_unavailable(exc):
                raise DeviceError(
                    f"MYO {self.name!r}: no Bluetooth adapter ({type(exc).__name__}: {exc}). Plug in "
                    "or switch on Bluetooth (Linux: `systemctl start bluetooth`, `rfkill unblock "
                    "bluetooth`)."
                ) from None
            raise DeviceError(
                f"MYO {self.name!r}: could not connect to {self._address or 'the armband'} "
                f"({type(exc).__name__}: {exc}). Wake it (move it), check it is charged and not "
                "connected to Myo Connect or a phone, and retry."
            ) from None

    def _factory(self):
        if self._client_factory is not None:
            return self._client_factory
        from bleak import BleakClient

        return BleakClient

    async def _find_address(self) -> str:
        found = await scan_ble(self.config.scan_timeout_s, self._scanner)
        want = (self.config.device_name or "").lower()
        matches = [(r.rssi if r.rssi is not None else -999, r.address, r.name) for r in found
                   if (want and r.name.lower() == want) or (not want and r.is_myo)]
        if not matches:
            what = f"named {self.config.device_name!r}" if want else "advertising the MYO service"
            raise DeviceError(
                f"MYO {self.name!r}: no armband {what} found in a {self.config.scan_timeout_s:g} s "
                f"scan ({len(found)} BLE devices seen). Wake it (move it or tap the logo), make sure "
                "it is not connected to another computer or phone, or set `address` in devices.toml."
            )
        return max(matches)[1]  # strongest signal

    async def _connect_once(self) -> None:
        if self._address is None:
            self._address = await self._find_address()
        client = self._factory()(self._address, disconnected_callback=self._on_disconnect,
                                 timeout=self.config.connect_timeout_s)
        try:
            await client.connect()
        except Exception as exc:
            if _bluetooth_unavailable(exc):
                raise
            if "not found" in str(exc).lower():
                raise DeviceError(
                    f"MYO {self.name!r}: {self._address} was not found by the host "
                    f"({type(exc).__name__}: {exc}): the armband is asleep, out of range, or not "
                    "seen in a scan since boot. Wake it (move it or tap the logo), bring it "
                    "closer, run `graspkit devices` to scan, and retry.") from None
            raise DeviceError(
                f"MYO {self.name!r}: the connection to {self._address} was refused or timed out "
                f"({type(exc).__name__}: {exc}). Wake the armband (move it), keep it within a "
                "few metres, disconnect it from Myo Connect or a phone, and retry; if it keeps "
                "failing, `bluetoothctl remove <address>` and scan again.") from None
        try:
            await self._setup(client)
        except BaseException:
            try:
                await client.disconnect()  # do not leave a half-set-up link behind
            except Exception as exc:  # noqa: BLE001 - the set-up's error is the one raised
                log.warning("MYO %r: disconnect after a failed set-up failed too (%s: %s)",
                            self.name, type(exc).__name__, exc)
            raise
        self._client = client
        self._connected_evt.set()

    async def _setup(self, client) -> None:
        fw = mp.parse_firmware_version(bytes(await self._read(client, mp.FIRMWARE_VERSION_CHAR,
                                                                "firmware version")))
        if fw.major < 1:
            raise DeviceError(
                f"MYO {self.name!r}: firmware {fw} is too old for raw EMG (needs 1.0 or later); "
                "update it once with Myo Connect on Windows or macOS, then retry")
        info = mp.parse_myo_info(bytes(await self._read(client, mp.MYO_INFO_CHAR, "MYO info")))
        self._info = {"model": "Thalmic Labs MYO", "address": str(self._address),
                      "firmware": str(fw), "serial": info.serial, "sku": str(info.sku)}
        await self._check_battery(client)
        if client.services.get_characteristic(mp.BATTERY_LEVEL_CHAR) is not None:
            try:  # the Battery Service notifies a changed level: no need to wait for the next poll
                await client.start_notify(mp.BATTERY_LEVEL_CHAR, self._on_battery)
            except Exception as exc:  # noqa: BLE001 - recorded; the poll reads it anyway
                self._stats.extra["battery_error"] = f"battery notifications: {type(exc).__name__}: {exc}"
        if self.config.never_sleep:
            await self._write(client, mp.cmd_set_sleep_mode(mp.SleepMode.NEVER_SLEEP))
        self._first_emg.clear()
        for i, uuid in enumerate(mp.EMG_DATA_CHARS):
            await self._notify(client, uuid, self._emg_handler(i), f"EMG data {i}")
        if self.config.imu:
            await self._notify(client, mp.IMU_DATA_CHAR, self._on_imu, "IMU data")
        emg = mp.EmgMode.SEND_EMG_RAW if self.config.emg_mode == "raw" else mp.EmgMode.SEND_EMG
        imu = mp.ImuMode.SEND_DATA if self.config.imu else mp.ImuMode.NONE
        await self._write(client, mp.cmd_set_mode(emg, imu, mp.ClassifierMode.DISABLED))
        if self.config.vibrate_on_connect:
            await self._write(client, mp.cmd_vibrate(mp.VibrationType.SHORT))
        wait = self.config.first_packet_timeout_s
        if wait > 0 and not await asyncio.get_running_loop().run_in_executor(
                None, self._first_emg.wait, wait):
            raise DeviceError(
                f"MYO {self.name!r}: notifications did not start: subscribed to the four EMG "
                f"characteristics and set {self.config.emg_mode} EMG mode, but no EMG packet "
                f"came within {wait:g} s. Another program (Myo Connect, a phone, a second "
                "graspkit) may hold the armband's mode; close it, re-seat the armband and retry.")

    async def _read(self, client, uuid: str, what: str) -> bytearray:
        """Read a characteristic; a missing one means this is not (or not fully) a MYO."""
        try:
            return await client.read_gatt_char(uuid)
        except Exception as exc:
            if _char_missing(exc):
                raise DeviceError(
                    f"MYO {self.name!r}: the device at {self._address} has no {what} "
                    f"characteristic ({uuid}): it is not a MYO armband, or its GATT table was "
                    "cached from another device. Check `address`, or remove the device from the "
                    "host's Bluetooth list (`bluetoothctl remove <address>`) and retry.") from None
            raise

    async def _read_health(self, client) -> tuple[int | None, str, int | None]:
        """``(battery %, its source, RSSI dBm)``: the battery through GATT where visible, else
        BlueZ's Battery1, else unknown (None); the RSSI where BlueZ has one.

        BlueZ 5.48+ hides the Battery Service from GATT clients (its battery plugin owns it),
        so on a stock Linux the GATT read fails and BlueZ's D-Bus object has the value."""
        percent, source = None, "unknown"
        try:
            percent, source = int((await client.read_gatt_char(mp.BATTERY_LEVEL_CHAR))[0]), "gatt"
        except Exception as exc:  # noqa: BLE001 - any failure: ask the host stack instead
            if not _char_missing(exc):
                self._stats.extra["battery_error"] = f"{type(exc).__name__}: {exc}"
        reader = self._host_reader
        if reader is None:
            from .bluez_battery import read_bluez_device as reader
        host = await reader(str(self._address))
        if percent is None and host.get("battery_percent") is not None:
            percent, source = int(host["battery_percent"]), "bluez"
        return percent, source, host.get("rssi_dbm")

    async def _check_battery(self, client) -> None:
        percent, source, rssi = await self._read_health(client)
        self._battery_noted(percent, source, rssi)

    def _battery_noted(self, percent, source: str, rssi=None) -> None:
        for ev in self._battery.note(percent, self._clock(), source, rssi):
            log.warning("MYO %r: %s", self.name, ev["message"])
            self._events.put(ev)
        self._info["battery_percent"] = "unknown" if self._battery.percent is None else f"{self._battery.percent:g}"
        self._info["battery_source"] = self._battery.source

    def _on_battery(self, _char, data: bytearray) -> None:
        """A Battery Level notification (0x2A19: one byte, percent)."""
        if data:
            self._battery_noted(int(data[0]), "gatt")

    async def _poll_battery(self) -> None:
        """Read the battery (and the signal) whenever a reading is due, while connected."""
        while not self._closing:
            await asyncio.sleep(0.25)
            if self._battery.due(self._clock()) and self.link_up:
                try:
                    await self._check_battery(self._client)
                except Exception as exc:  # noqa: BLE001 - recorded; the next reading is another try
                    self._stats.extra["battery_error"] = f"{type(exc).__name__}: {exc}"
                    self._battery.note(None, self._clock())

    async def _notify(self, client, uuid: str, callback, what: str) -> None:
        # BlueZ: StartNotify, never AcquireNotify. StartNotify hands every notification of
        # every characteristic over as one stream of D-Bus signals, each sent as it arrives
        # (gatt-client.c flushes the Value change at once), so the callbacks come in the
        # link's order; AcquireNotify gives each characteristic a socket of its own, and which
        # socket the event loop reads first decides the order. The IMU is numbered from where
        # its packets sit among the EMG's (acquisition.sync.order), so the order is data.
        # (bleak's default since 3.0.2; said here so that no default can change it.)
        try:
            await client.start_notify(uuid, callback, bluez={"use_start_notify": True})
        except Exception as exc:
            hint = ("the armband does not offer it (not a MYO, or a stale GATT cache: "
                    "`bluetoothctl remove <address>`)" if _char_missing(exc) else
                    "the host refused the subscription (another program may hold it; "
                    "BlueZ: `Notify acquired` / `NotPermitted`)")
            raise DeviceError(
                f"MYO {self.name!r}: notifications did not start on {what} ({uuid}): "
                f"{type(exc).__name__}: {exc}; {hint}.") from None

    async def _write(self, client, data: bytes) -> None:
        await client.write_gatt_char(mp.COMMAND_CHAR, data, response=True)

    # -- notifications (on the loop thread) ------------------------------------------
    def _emg_handler(self, index: int):
        def handler(_char, data: bytearray) -> None:
            self._on_emg(index, data)

        return handler

    def _on_emg(self, index: int, data: bytearray) -> None:
        """One EMG notification.

        The round-robin index fixes the number of lost packets modulo 4. When host time since
        the previous packet suggests a whole round of four (or more) went missing as well, the
        packet and the next few are held back (:data:`HOLD_PACKETS`, ~60 ms, and until a host
        stall's backlog, one clump of receipts, has all been handed over): a delivery stall
        and a lost round look alike on one packet, but only after a real loss do the following
        packets stay late against the stream's schedule (see :func:`rounds_lost`). These
        counts are the driver's own, decided ~60 ms after the fact; the recorder numbers
        the stream again from the characteristic and receipt times (``acquisition.sync``)
        and renumbers the whole trial offline."""
        now = self._clock()
        self._first_emg.set()
        try:
            samples = mp.parse_emg(data)
        except ValueError:
            self._stats.extra["bad_packets"] = self._stats.extra.get("bad_packets", 0) + 1
            return
        if self._hold:
            last = self._hold[-1]
            self._hold.append((index, samples, now, (index - last[0] - 1) % 4))
            in_clump = now - last[2] < CLUMP_NS
            if (len(self._hold) >= HOLD_PACKETS and not in_clump) or len(self._hold) >= MAX_HOLD_PACKETS:
                self._resolve_hold()
            elif self._loop is not None:  # packets stop coming: decide with what was held
                if self._hold_timer is not None:
                    self._hold_timer.cancel()
                self._hold_timer = self._loop.call_later(2 * HOLD_PACKETS * EMG_PERIOD_NS / 1e9,
                                                         self._resolve_hold)
            return
        if self._prev_char is None:
            self._emit_emg(index, samples, now, 0, None)
            return
        prev_ns = self._prev_emg_ns
        lost = infer_lost(self._prev_char, index, now - prev_ns)
        residue = (index - self._prev_char - 1) % 4
        reconnect = self._after_reconnect.pop("emg", False)
        if lost > residue and not reconnect and self._env:
            self._hold = [(index, samples, now, residue)]
            self._hold_meta = (self._emg_seq, prev_ns, lost)
            if self._loop is not None:
                self._hold_timer = self._loop.call_later(2 * HOLD_PACKETS * EMG_PERIOD_NS / 1e9,
                                                         self._resolve_hold)
            return
        self._emit_emg(index, samples, now, lost, prev_ns, disconnect=reconnect)

    def _resolve_hold(self) -> None:
        if not self._hold:
            return
        held, self._hold = self._hold, []
        if self._hold_timer is not None:
            self._hold_timer.cancel()
            self._hold_timer = None
        seq0, prev_ns, lost_by_time = self._hold_meta
        offset = self._env[0][1]
        seq, lateness = seq0, []
        for _i, _s, t, r in held:
            seq += 1 + r
            lateness.append(t - (offset + seq * EMG_PERIOD_NS))
        k = rounds_lost(min(lateness))
        if 4 * k + held[0][3] < lost_by_time:
            self._stats.extra["stalls"] = self._stats.extra.get("stalls", 0) + 1
        for j, (i, smp, t, r) in enumerate(held):
            self._emit_emg(i, smp, t, r + 4 * k if j == 0 else r, prev_ns if j == 0 else self._prev_emg_ns)

    def _emit_emg(self, index: int, samples, now: int, lost: int, prev_ns: int | None,
                  disconnect: bool = False) -> None:
        if disconnect:
            # the disconnect gap: from the last packet before the drop to this one
            self._record_gap(Gap(f"{self.name}/emg", self._emg_seq, lost, now, "disconnect",
                                 prev_ns or self._dropped_ns))
            self._env.clear()  # the schedule restarts with the new connection
        elif lost:
            self._stats.gaps += 1
            self._stats.extra["lost_emg"] += lost
            self._record_gap(Gap(f"{self.name}/emg", self._emg_seq, lost, now, "lost", prev_ns))
        self._emg_seq += 1 + lost
        self._prev_char, self._prev_emg_ns = index, now
        self._stats.received += 1
        # lower envelope of (receipt - seq * period): the schedule, packets are never early
        v = now - self._emg_seq * EMG_PERIOD_NS
        env = self._env
        while env and env[-1][1] >= v:
            env.pop()
        env.append((self._emg_seq, v))
        while env[0][0] < self._emg_seq - ENVELOPE_PACKETS:
            env.popleft()
        self._put(self._emg, EmgPacket(samples=samples, host_ns=now, characteristic=index, seq=self._emg_seq))

    def _on_imu(self, _char, data: bytearray) -> None:
        now = self._clock()
        try:
            q, a, g = mp.parse_imu(data)
        except ValueError:
            self._stats.extra["bad_packets"] = self._stats.extra.get("bad_packets", 0) + 1
            return
        lost = 0
        if self._prev_imu_ns is not None:
            lost = lost_between(now - self._prev_imu_ns, IMU_PERIOD_NS)
            if lost < 2:  # IMU has no counter: only a clear hole in time counts
                lost = 0
        if lost and not self._after_reconnect.pop("imu", False):
            self._stats.extra["lost_imu"] += lost
            self._record_gap(Gap(f"{self.name}/imu", self._imu_seq, lost, now, "lost", self._prev_imu_ns))
        self._after_reconnect.pop("imu", None)
        self._imu_seq += 1 + lost
        self._prev_imu_ns = now
        self._put(self._imu, ImuPacket(quaternion=q, accel_g=a, gyro_dps=g, host_ns=now, seq=self._imu_seq))

    def _put(self, q: DropOldestQueue, item) -> None:
        if not q.put(item):
            self._stats.dropped_queue_full += 1

    def _record_gap(self, gap: Gap) -> None:
        self._gaps.append(gap)
        self._events.put({"type": "device_gap", "device": self.name, "stream": gap.stream, "kind": gap.kind,
                          "start_ns": gap.start_ns, "end_ns": gap.time_ns, "lost_packets": gap.missing})

    # -- disconnects ------------------------------------------------------------------
    def _on_disconnect(self, _client) -> None:
        """bleak calls this when the link drops (on the loop; handled there in any case)."""
        if self._closing or self._loop is None:
            return
        try:
            on_loop = asyncio.get_running_loop() is self._loop
        except RuntimeError:
            on_loop = False
        if on_loop:
            self._handle_disconnect()
        else:
            self._loop.call_soon_threadsafe(self._handle_disconnect)

    def _handle_disconnect(self) -> None:
        if self._closing:
            return
        self._resolve_hold()
        self._connected_evt.clear()
        self._stats.disconnects += 1
        self._dropped_ns = self._clock()
        self._events.put({"type": "device_disconnected", "device": self.name,
                          "host_ns": self._dropped_ns})
        if self.config.reconnect and self._loop is not None:
            self._reconnect_task = self._loop.create_task(self._reconnect())

    async def _reconnect(self) -> None:
        delay, max_delay = self.config.reconnect_backoff_s, self.config.reconnect_max_backoff_s
        attempts = 0
        give_up = self._clock() + int(self.config.reconnect_give_up_s * 1e9)
        while not self._closing:
            attempts += 1
            if self._clock() > give_up:
                self.error = (
                    f"MYO {self.name!r}: the link dropped and the armband did not come back within "
                    f"{self.config.reconnect_give_up_s:g} s ({attempts - 1} attempts, last: "
                    f"{self._stats.extra.get('last_error', '?')}). Check its battery and distance, "
                    "then reconnect."
                )
                return
            try:
                # the first packets after the gap continue the sequences from the time elapsed;
                # what was missed is the disconnect gap, not lost notifications
                self._after_reconnect = {"emg": True, "imu": True}
                await self._connect_once()
                self._events.put({"type": "device_reconnected", "device": self.name,
                                  "host_ns": self._clock(), "attempts": attempts})
                return
            except Exception as exc:  # noqa: BLE001 - any failure means: try again later
                self._stats.extra["last_error"] = f"{type(exc).__name__}: {exc}"
                await asyncio.sleep(delay)
                delay = min(delay * 2, max_delay)

    # -- BiosignalSource --------------------------------------------------------------
    def read_emg(self, timeout: float | None = None) -> EmgPacket | None:
        return self._emg.get(timeout)

    def read_imu(self, timeout: float | None = None) -> ImuPacket | None:
        return self._imu.get(timeout)

    def events(self) -> list[dict[str, Any]]:
        """Gap / disconnect / vibrate events since the last call (for the /events topic)."""
        return drain(self._events)

    def gaps(self) -> list[Gap]:
        return list(self._gaps)

    def wait_connected(self, timeout: float) -> bool:
        return self._connected_evt.wait(timeout)

    def vibrate(self, duration: str = "short") -> int:
        """Buzz the armband; returns the host time the command was acknowledged."""
        kind = {"short": mp.VibrationType.SHORT, "medium": mp.VibrationType.MEDIUM,
                "long": mp.VibrationType.LONG}.get(duration)
        if kind is None:
            raise ValueError(f"vibrate duration must be short, medium or long, not {duration!r}")
        if not self.link_up:
            raise DeviceError(f"MYO {self.name!r} is not connected; cannot vibrate")
        async def timed_write(client) -> tuple[int, int]:
            # stamped on the loop thread, right around the write: the hop from the caller's
            # thread (milliseconds on a busy host) is not part of the link's round trip
            a = self._clock()
            await self._write(client, mp.cmd_vibrate(kind))
            return a, self._clock()

        t0, t1 = self._call(timed_write(self._client), 5)
        self._events.put({"type": "vibrate", "device": self.name, "duration": duration,
                          "sent_ns": t0, "ack_ns": t1})
        return t1

    def battery_percent(self) -> int | None:
        """Now, through GATT or BlueZ (see :meth:`_read_health`); None when neither tells."""
        if not self.link_up:
            raise DeviceError(f"MYO {self.name!r} is not connected; cannot read its battery")
        return self._call(self._read_health(self._client), 5)[0]

    def health(self) -> dict[str, Any]:
        """The last battery reading (polled every ``battery_poll_s``, and notified by the armband
        where the host shows its Battery Service) and the signal where BlueZ gives it."""
        return self._battery.health()

    def stage(self, object_id: str, orientation: str) -> None:
        """A trial begins: a battery below a threshold warns again in it, a second from now
        (after the recorder has set aside what happened before the trial)."""
        self._battery.rearm(self._clock())

    def close(self) -> None:
        self._closing = True
        if self._loop is not None and self._client is not None:
            async def _bye(client):
                try:
                    if client.is_connected:
                        await self._write(client, mp.cmd_set_mode(mp.EmgMode.NONE, mp.ImuMode.NONE))
                        if self.config.never_sleep:
                            await self._write(client, mp.cmd_set_sleep_mode(mp.SleepMode.NORMAL))
                        for uuid in (*mp.EMG_DATA_CHARS, mp.IMU_DATA_CHAR):
                            await client.stop_notify(uuid)
                except Exception as exc:  # noqa: BLE001 - closing goes on; the reason is logged
                    self._close_failed("switch streaming off (it streams and stays awake until "
                                       "it times out)", exc)
                try:
                    await client.disconnect()
                except Exception as exc:  # noqa: BLE001 - closing goes on; the reason is logged
                    self._close_failed("disconnect", exc)
            try:
                self._call(_bye(self._client), 10)
            except Exception as exc:  # noqa: BLE001 - closing goes on; the reason is logged
                self._close_failed("say goodbye", exc)
        self._client = None
        self._open = False
        self._connected_evt.clear()
        self._shutdown_loop()
        self._battery_task = None

    async def _start_polling(self) -> asyncio.Task:
        return asyncio.get_running_loop().create_task(self._poll_battery())

    def _close_failed(self, what: str, exc: BaseException) -> None:
        self._stats.extra["close_error"] = f"{what}: {type(exc).__name__}: {exc}"
        log.warning("MYO %r: could not %s while closing (%s: %s)", self.name, what, type(exc).__name__, exc)

    def _shutdown_loop(self) -> None:
        if self._loop is not None and self._thread is not None:
            loop = self._loop

            async def _cancel_all():
                for t in asyncio.all_tasks(loop):
                    if t is not asyncio.current_task():
                        t.cancel()

            try:
                asyncio.run_coroutine_threadsafe(_cancel_all(), loop).result(2)
            except Exception as exc:  # noqa: BLE001 - the loop is stopped next in any case
                log.debug("MYO %r: cancelling the loop's tasks: %s", self.name, exc)
            loop.call_soon_threadsafe(loop.stop)
            self._thread.join(timeout=5)
        self._thread = None
        self._loop = None

    @property
    def is_connected(self) -> bool:
        """True from connect() to close(), also while reconnecting after a drop (the gap is
        recorded); False once the driver gave up (then ``error`` says why). See ``link_up``."""
        return self._open and self.error is None

    @property
    def link_up(self) -> bool:
        """The BLE link is up and streaming is set up right now."""
        return self._open and self._client is not None and bool(getattr(self._client, "is_connected", False)) \
            and self._connected_evt.is_set()

    def queue_depth(self) -> int:
        return self._emg.qsize()

    def info(self) -> dict[str, str]:
        d = super().info()
        d.update(self._info)
        d["emg_mode"] = self.config.emg_mode
        return d

    def stats(self) -> DeviceStats:
        return self._stats


@dataclass
class MyoScanResult:
    address: str
    name: str
    rssi: int | None
    is_myo: bool = field(default=True)


async def scan_ble(timeout: float = 5.0, scanner: Any = None) -> list[MyoScanResult]:
    """Every BLE device a scan sees, each marked whether it advertises the MYO control
    service: the one scan loop behind ``graspkit devices`` and a driver looking for its
    armband."""
    if scanner is None:
        from bleak import BleakScanner

        scanner = BleakScanner
    found = await scanner.discover(timeout=timeout, return_adv=True)
    return [MyoScanResult(addr, adv.local_name or dev.name or "", adv.rssi,
                          mp.CONTROL_SERVICE in [u.lower() for u in (adv.service_uuids or [])])
            for addr, (dev, adv) in found.items()]


async def scan_myos(timeout: float = 5.0, scanner: Any = None) -> list[MyoScanResult]:
    """MYO armbands advertising nearby (by the MYO control service UUID)."""
    return [r for r in await scan_ble(timeout, scanner) if r.is_myo]


def _run_coroutine(make_coro, timeout: float):
    """``asyncio.run`` that also works where this thread already runs an event loop
    (Jupyter, or a Playwright sync session): the coroutine then gets a loop of its own on
    a helper thread."""
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return asyncio.run(asyncio.wait_for(make_coro(), timeout))
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="myo-scan") as pool:
        return pool.submit(lambda: asyncio.run(asyncio.wait_for(make_coro(), timeout))).result()


def scan_myos_sync(timeout: float = 5.0, scanner: Any = None) -> list[MyoScanResult]:
    """:func:`scan_myos` from synchronous code; raises DeviceError "no Bluetooth adapter"."""
    try:
        return _run_coroutine(lambda: scan_myos(timeout, scanner), timeout + 5)
    except Exception as exc:
        if _bluetooth_unavailable(exc):
            raise DeviceError(
                f"no Bluetooth adapter ({type(exc).__name__}: {exc}). Plug in or switch on "
                "Bluetooth; on Linux BlueZ must be running (`systemctl start bluetooth`, "
                "`rfkill unblock bluetooth`)."
            ) from None
        raise DeviceError(f"Bluetooth scan failed ({type(exc).__name__}: {exc})") from None


# -- graspkit devices (the myo type's scan and check) ------------------------------------
def scan_armbands(timeout_s: float = 4.0, scanner: Any = None, **_options) -> tuple[list[Finding], str]:
    """MYO armbands advertising nearby, from one BLE scan."""
    try:
        found = scan_myos_sync(timeout_s, scanner)
    except DeviceError as exc:
        return [], str(exc)
    findings = [Finding("myo", r.address, Status.OK, f"{r.name or 'MYO'} at {r.address} (RSSI {r.rssi} dBm)",
                        dataclasses.asdict(r)) for r in found]
    if not found:
        return findings, (f"no MYO armband found in a {timeout_s:g} s BLE scan; wake it "
                          "(move it) and make sure no phone or Myo Connect holds it")
    return findings, ""


def check_armband(cfg: MyoConfig, client_factory=None, scanner=None, packet_timeout_s: float = 2.0,
                  **_seams) -> Finding:
    """Connect and wait for one EMG packet."""
    band = MyoArmband(cfg, client_factory=client_factory, scanner=scanner)
    try:
        band.connect()
        try:
            pkt = band.read_emg(timeout=packet_timeout_s)
            info = band.info()
        finally:
            band.close()
    except DeviceError as exc:
        return Finding("myo", cfg.name, Status.FAIL, str(exc))
    if pkt is None:
        return Finding("myo", cfg.name, Status.FAIL,
                       f"MYO {cfg.name!r}: connected (firmware {info.get('firmware')}) but no EMG packet "
                       f"within {packet_timeout_s:g} s after setting raw EMG mode. Re-seat the armband, "
                       "charge it, and retry.", info)
    return Finding("myo", cfg.name, Status.OK,
                   f"MYO {info.get('serial')} firmware {info.get('firmware')}, battery "
                   f"{info.get('battery_percent')}%, EMG streaming", info)
