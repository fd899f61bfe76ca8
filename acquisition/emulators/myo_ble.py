"""A fake MYO armband at the BLE client-library boundary (the part of ``bleak`` we use).

:class:`FakeMyoPeripheral` is the armband: its GATT table (the MYO services and
characteristics from ``myohw.h``, thalmiclabs/myo-bluetooth at ec3f4a0, plus the standard
battery service: ``BatteryLevelCharacteristic = 0x2a19``, "Read/notify"), the commands written to
it, and a signal generator that notifies protocol-correct bytes once its mode says so: raw EMG
as 16-byte packets (2 samples x 8 int8) round-robin over the four EMG characteristics at 100
notifications/s (200 Hz samples), IMU as 20-byte packets at 50 Hz. Loss and burst patterns
drop notifications the way a congested BLE link does, and :meth:`disconnect_now` drops the link.

:meth:`FakeMyoPeripheral.client` is a drop-in for ``bleak.BleakClient`` (pass it as the
driver's ``client_factory``). Its ``start_notify`` takes bleak's BlueZ arguments (bleak 2.1+,
``bleak.args.bluez.BlueZNotifyArgs``: ``use_start_notify`` picks BlueZ's ``StartNotify`` over
``AcquireNotify``, org.bluez.GattCharacteristic(5), BlueZ 5.79) and records them in
``subscriptions``; it delivers in the link's order either way; :class:`FakeScanner` stands in for ``bleak.BleakScanner`` and
returns real ``BLEDevice``/``AdvertisementData`` objects.

EMG packet ``n`` carries samples ``2n`` and ``2n+1``; sample ``i`` of channel ``c`` is
:func:`emg_value` ``(i, c)``, so a test can check every byte the driver hands on.

The battery drains (``battery_drain_per_s``, from ``battery`` now): the Battery Level is one
byte, whole percent, read on request and, to a client that subscribed, notified when it
changes, as the Bluetooth Battery Service 1.0 (section 3.1) has it. A host stack that hides
the service (``hide_battery_service``, BlueZ 5.48+) sees those notifications itself:
:meth:`FakeMyoPeripheral.battery_level` is what its ``Battery1.Percentage`` reports
(``acquisition.emulators.bluez_dbus.FakeBlueZ`` takes it).
"""

from __future__ import annotations

import asyncio
import math
import random
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from acquisition.drivers import myo_protocol as mp


def emg_value(i: int, c: int) -> int:
    """Deterministic int8 test signal: sample ``i`` of channel ``c``."""
    return int(round(100 * math.sin(0.05 * i * (c + 1) + c)))


def emg_packet(n: int) -> bytes:
    import numpy as np

    samples = np.array([[emg_value(2 * n + s, c) for c in range(8)] for s in range(2)])
    return mp.encode_emg(samples)


def imu_packet(n: int, buzz: bool = False) -> bytes:
    """IMU packet ``n``; ``buzz``: sampled while the vibration motor runs (the accelerometer
    shakes by a few tenths of a g at the motor's frequency, aliased at 50 Hz)."""
    a = 0.01 * n
    q = (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2))  # slow rotation about z
    acc = (0.0, 0.0, 1.0)
    if buzz:
        s = 0.3 if n % 2 else -0.3
        acc = (s, -s, 1.0 + s)
    return mp.encode_imu(q, acc, (0.0, 0.0, 28.6))


# how long the motor runs for each myohw vibration type (short, medium, long), seconds
VIBRATION_S = {1: 0.25, 2: 0.5, 3: 1.0}


@dataclass
class RadioTiming:
    """Where the time goes between the armband and the host, for calibration to recover.

    ``uplink_s``: a sample is notified this long after it was taken (the true transport
    latency the sync subtracts). ``downlink_s``: a written command takes this long to reach
    the armband (its ATT response then takes ``uplink_s`` back). ``motor_onset_s``: from the
    vibrate command to the motor moving the accelerometer.
    """

    uplink_s: float = 0.0
    downlink_s: float = 0.0
    motor_onset_s: float = 0.02


@dataclass
class LinkPattern:
    """Which notifications the radio link loses.

    ``drop_emg``/``drop_imu``: explicit packet numbers to lose. ``loss_prob``: independent
    loss of each notification. ``burst_every``/``burst_len``: every ``burst_every`` EMG packets,
    lose ``burst_len`` in a row (interference). ``seed`` makes the random part repeatable.
    """

    drop_emg: set[int] = field(default_factory=set)
    drop_imu: set[int] = field(default_factory=set)
    loss_prob: float = 0.0
    burst_every: int = 0
    burst_len: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)

    def lose_emg(self, n: int) -> bool:
        if n in self.drop_emg:
            return True
        if self.burst_every and self.burst_len and n % self.burst_every >= self.burst_every - self.burst_len:
            return True
        return self.loss_prob > 0 and self._rng.random() < self.loss_prob

    def lose_imu(self, n: int) -> bool:
        return n in self.drop_imu or (self.loss_prob > 0 and self._rng.random() < self.loss_prob)


class VirtualClock:
    """A settable host clock for :meth:`FakeMyoPeripheral.replay` (call it for the time)."""

    def __init__(self, now_ns: int = 1_000_000_000):
        self.now_ns = now_ns

    def __call__(self) -> int:
        return self.now_ns


@dataclass
class FakeCharacteristic:
    uuid: str
    properties: list[str]
    handle: int
    description: str = ""


@dataclass
class FakeService:
    uuid: str
    characteristics: list[FakeCharacteristic]


class FakeServices:
    """The subset of ``BleakGATTServiceCollection`` a driver reads."""

    def __init__(self, services: list[FakeService]):
        self._services = services

    def __iter__(self):
        return iter(self._services)

    @property
    def services(self) -> dict[int, FakeService]:
        return dict(enumerate(self._services))

    def get_characteristic(self, uuid: str) -> FakeCharacteristic | None:
        for s in self._services:
            for c in s.characteristics:
                if c.uuid == str(uuid).lower():
                    return c
        return None


def _gatt(hide_battery: bool = False, missing: frozenset[str] = frozenset()) -> FakeServices:
    """The MYO's GATT table. ``hide_battery``: what a BlueZ 5.48+ host shows, whose battery
    plugin claims the Battery Service (bleak issue #393); ``missing``: characteristics left out
    (another device at that address, or a stale GATT cache)."""
    h = iter(range(0x10, 0x100, 3))
    ch = lambda u, *p: FakeCharacteristic(u, list(p), next(h))  # noqa: E731
    services = [
        FakeService(mp.CONTROL_SERVICE, [ch(mp.MYO_INFO_CHAR, "read"),
                                         ch(mp.FIRMWARE_VERSION_CHAR, "read"),
                                         ch(mp.COMMAND_CHAR, "write")]),
        FakeService(mp.IMU_SERVICE, [ch(mp.IMU_DATA_CHAR, "notify"),
                                     ch(mp.MOTION_EVENT_CHAR, "indicate")]),
        FakeService(mp.CLASSIFIER_SERVICE, [ch(mp.CLASSIFIER_EVENT_CHAR, "indicate")]),
        FakeService(mp.EMG_SERVICE, [ch(u, "notify") for u in mp.EMG_DATA_CHARS]),
        FakeService(mp.BATTERY_SERVICE, [ch(mp.BATTERY_LEVEL_CHAR, "read", "notify")]),
    ]
    if hide_battery:
        services = [s for s in services if s.uuid != mp.BATTERY_SERVICE]
    for s in services:
        s.characteristics = [c for c in s.characteristics if c.uuid not in missing]
    return FakeServices(services)


class FakeMyoPeripheral:
    """One armband. It outlives client objects, as a real one outlives connections."""

    def __init__(self, address: str = "C8:2F:84:E5:88:1B", name: str = "Myo",
                 link: LinkPattern | None = None, battery: int = 87,
                 firmware: mp.FirmwareVersion = mp.FirmwareVersion(1, 5, 1970, 2),
                 serial: bytes = bytes.fromhex("1b88e5842fc8"), speed: float = 1.0,
                 hide_battery_service: bool = False, missing_chars: frozenset[str] = frozenset(),
                 radio: RadioTiming | None = None, battery_drain_per_s: float = 0.0):
        self.address = address
        self.name = name
        self.link = link or LinkPattern()
        self.battery_drain_per_s = battery_drain_per_s
        self.battery = battery  # the level now (a setter: the drain starts from it)
        self.firmware = firmware
        self.info = mp.MyoInfo(serial, 0x0001, 0, 0, 0, 0, 1)
        self.speed = speed  # >1 streams faster than real time; 0: only scripted replay()
        self.available = True  # False: connect() fails, as with an armband out of range
        self.commands: list[bytes] = []  # every write to the command characteristic
        self.emg_mode = mp.EmgMode.NONE
        self.imu_mode = mp.ImuMode.NONE
        self.sleep_mode = mp.SleepMode.NORMAL
        self.vibrations: list[int] = []
        self.connections = 0
        self.emg_sent = 0  # packet numbers, continuing across reconnects (device time)
        self.imu_sent = 0
        self.emg_lost: list[int] = []
        self.services = _gatt(hide_battery_service, frozenset(missing_chars))
        self.radio = radio or RadioTiming()
        # host-stack failures: connect() raises this text; start_notify() refuses these uuids
        self.refuse_connect: str | None = None
        self.refuse_notify: set[str] = set()
        self.subscriptions: dict[str, dict] = {}  # uuid -> the BlueZ arguments it was subscribed with
        self.mute = False  # notifications accepted but nothing is ever sent (mode not applied)
        self.vibration_log: list[tuple[float, float]] = []  # (motor start, stop), loop time
        self._client: FakeBleakClient | None = None
        self.disconnect_after_emg: int | None = None  # drop the link after this many packets
        self._dropped_at: float | None = None

    @property
    def battery(self) -> int:
        return self.battery_level()

    @battery.setter
    def battery(self, percent: float) -> None:
        self._battery_at = (float(percent), time.monotonic())

    def battery_level(self) -> int:
        """The Battery Level now: whole percent (0-100), draining at ``battery_drain_per_s``."""
        level, since = self._battery_at
        return int(min(100.0, max(0.0, round(level - self.battery_drain_per_s * (time.monotonic() - since)))))

    # bleak.BleakClient(address_or_ble_device, disconnected_callback=None, ..., timeout=...)
    def client(self, address_or_ble_device, disconnected_callback=None, **kwargs) -> FakeBleakClient:
        addr = getattr(address_or_ble_device, "address", address_or_ble_device)
        return FakeBleakClient(self, str(addr), disconnected_callback)

    def replay(self, loop: asyncio.AbstractEventLoop, script: list[tuple[int, int]], clock: VirtualClock,
               timeout: float = 5.0) -> None:
        """Deliver EMG packets ``(arrival_ns, packet_number)`` at scripted host times.

        The connected client's callbacks are called in order, with ``clock`` set to each arrival
        time first, so a driver built with ``clock=clock`` sees exactly these receipt times (loss,
        bursts and stalls without depending on the test machine's scheduling). Packets left out
        of the script are lost. Streaming must be paused (``speed=0`` when constructed).
        """
        client = self._client
        if client is None:
            raise RuntimeError("no client is connected")

        async def run():
            for t, n in script:
                clock.now_ns = t
                uuid = mp.EMG_DATA_CHARS[n % 4]
                cb = client._callbacks.get(uuid)
                if cb is not None:
                    cb(self.services.get_characteristic(uuid), bytearray(emg_packet(n)))

        asyncio.run_coroutine_threadsafe(run(), loop).result(timeout)

    def scanner(self) -> FakeScanner:
        return FakeScanner([self])

    def disconnect_now(self) -> None:
        """The link drops (armband out of range, battery pulled). Callable from any thread."""
        c = self._client
        if c is not None and c._loop is not None:
            c._loop.call_soon_threadsafe(c._drop)

    def handle_command(self, data: bytes) -> None:
        cmd, payload = mp.parse_command(bytes(data))
        self.commands.append(bytes(data))
        if cmd == mp.Command.SET_MODE:
            self.emg_mode, self.imu_mode = mp.EmgMode(payload[0]), mp.ImuMode(payload[1])
        elif cmd == mp.Command.SET_SLEEP_MODE:
            self.sleep_mode = mp.SleepMode(payload[0])
        elif cmd == mp.Command.VIBRATE:
            self.vibrations.append(payload[0])
            loop = asyncio.get_running_loop()
            start = loop.time() + self.radio.motor_onset_s
            self.vibration_log.append((start, start + VIBRATION_S.get(payload[0], 0.3)))

    def vibrating(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.vibration_log)

    def read(self, uuid: str) -> bytes:
        u = str(uuid).lower()
        if self.services.get_characteristic(u) is None:
            raise _bleak_error(f"Characteristic {uuid} was not found!")
        if u == mp.FIRMWARE_VERSION_CHAR:
            return mp.encode_firmware_version(self.firmware)
        if u == mp.MYO_INFO_CHAR:
            return mp.encode_myo_info(self.info)
        if u == mp.BATTERY_LEVEL_CHAR:
            return bytes([self.battery_level()])
        raise _bleak_error(f"characteristic {uuid} is not readable")


class FakeBleakClient:
    """Implements connect, disconnect, is_connected, services, read_gatt_char,
    write_gatt_char, start_notify and stop_notify like ``bleak.BleakClient``."""

    def __init__(self, dev: FakeMyoPeripheral, address: str, disconnected_callback=None):
        self._dev = dev
        self.address = address
        self._disconnected_callback = disconnected_callback
        self._connected = False
        self._callbacks: dict[str, Callable] = {}
        self._task: asyncio.Task | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def services(self) -> FakeServices:
        if not self._connected:
            raise _bleak_error("Service Discovery has not been performed yet")
        return self._dev.services

    async def connect(self, **kwargs) -> bool:
        await asyncio.sleep(0.005)
        if self._dev.refuse_connect:
            raise _bleak_error(self._dev.refuse_connect)
        if not self._dev.available or self.address.upper() != self._dev.address.upper():
            raise _bleak_error(f"Device with address {self.address} was not found.")
        self._connected = True
        self._loop = asyncio.get_running_loop()
        dev = self._dev
        if dev._dropped_at is not None:  # packets the armband made while nobody listened
            missed = int((asyncio.get_running_loop().time() - dev._dropped_at) / (0.01 / max(dev.speed, 1e-9)))
            dev.emg_sent += missed
            dev.imu_sent += missed // 2
            dev._dropped_at = None
        dev._client = self
        dev.connections += 1
        self._task = asyncio.get_running_loop().create_task(self._stream())
        return True

    async def disconnect(self) -> bool:
        self._stop()
        return True

    async def __aenter__(self):
        await self.connect()
        return self

    async def __aexit__(self, *exc):
        await self.disconnect()

    def _stop(self) -> None:
        self._connected = False
        self._callbacks.clear()
        if self._task is not None:
            self._task.cancel()
            self._task = None
        if self._dev._client is self:
            self._dev._client = None

    def _drop(self) -> None:
        was = self._connected
        self._stop()
        # a real armband forgets its streaming mode when the link drops, and keeps sampling
        self._dev.emg_mode, self._dev.imu_mode = mp.EmgMode.NONE, mp.ImuMode.NONE
        self._dev._dropped_at = self._loop.time() if self._loop else None
        if was and self._disconnected_callback is not None:
            self._disconnected_callback(self)

    def _need(self) -> None:
        if not self._connected:
            raise _bleak_error("Not connected")

    async def read_gatt_char(self, char_specifier, **kwargs) -> bytearray:
        self._need()
        await asyncio.sleep(0.001)
        return bytearray(self._dev.read(getattr(char_specifier, "uuid", char_specifier)))

    async def write_gatt_char(self, char_specifier, data, response=None) -> None:
        self._need()
        uuid = str(getattr(char_specifier, "uuid", char_specifier)).lower()
        if uuid != mp.COMMAND_CHAR:
            raise _bleak_error(f"characteristic {uuid} is not writable")
        r = self._dev.radio
        # a write with response: the command reaches the armband after the downlink half,
        # the ATT response comes back after the uplink half
        await asyncio.sleep(r.downlink_s)
        self._dev.handle_command(bytes(data))
        await asyncio.sleep(r.uplink_s)

    async def start_notify(self, char_specifier, callback, **kwargs) -> None:
        self._need()
        uuid = str(getattr(char_specifier, "uuid", char_specifier)).lower()
        if self._dev.services.get_characteristic(uuid) is None:
            raise _bleak_error(f"Characteristic {uuid} was not found!")
        if uuid in self._dev.refuse_notify:
            raise _bleak_error("[org.bluez.Error.NotPermitted] Notify acquired")
        # how the client subscribed (BlueZ: StartNotify, one ordered stream of D-Bus signals, or
        # AcquireNotify, a socket per characteristic whose order across them the host decides);
        # this fake delivers in the link's order either way, so a test checks what was asked
        self._dev.subscriptions[uuid] = dict(kwargs.get("bluez") or {})
        self._callbacks[uuid] = callback

    async def stop_notify(self, char_specifier) -> None:
        self._need()
        self._callbacks.pop(str(getattr(char_specifier, "uuid", char_specifier)).lower(), None)

    async def _stream(self) -> None:
        """10 ms ticks: one EMG notification each, one IMU notification every other tick."""
        dev = self._dev
        if dev.speed <= 0:
            return  # scripted delivery only (replay)
        period = 0.01 / dev.speed
        loop = asyncio.get_running_loop()
        t_next = loop.time()
        tick = 0
        chars = {u: dev.services.get_characteristic(u)
                 for u in (*mp.EMG_DATA_CHARS, mp.IMU_DATA_CHAR, mp.BATTERY_LEVEL_CHAR)}
        level = dev.battery_level()
        def deliver(uuid: str, payload: bytes) -> None:
            cb = self._callbacks.get(uuid) if self._connected else None
            if cb is not None:
                cb(chars[uuid], bytearray(payload))

        def send(uuid: str, payload: bytes) -> None:
            """Notify now, or after the radio's uplink latency (the sample was taken now)."""
            if dev.radio.uplink_s > 0:
                loop.call_later(dev.radio.uplink_s, deliver, uuid, payload)
            else:
                deliver(uuid, payload)

        while self._connected:
            t_next += period
            await asyncio.sleep(max(0.0, t_next - loop.time()))
            if not self._connected:
                return
            if tick % 10 == 0 and dev.battery_level() != level:  # the Battery Service notifies a change
                level = dev.battery_level()
                if chars[mp.BATTERY_LEVEL_CHAR] is not None:
                    deliver(mp.BATTERY_LEVEL_CHAR, bytes([level]))
            if dev.mute:
                tick += 1
                continue
            if dev.emg_mode in (mp.EmgMode.SEND_EMG, mp.EmgMode.SEND_EMG_RAW):
                n = dev.emg_sent
                dev.emg_sent += 1
                uuid = mp.EMG_DATA_CHARS[n % 4]
                if dev.link.lose_emg(n):
                    dev.emg_lost.append(n)
                elif uuid in self._callbacks:
                    send(uuid, emg_packet(n))
                if dev.disconnect_after_emg is not None and dev.emg_sent >= dev.disconnect_after_emg:
                    dev.disconnect_after_emg = None
                    self._drop()
                    return
            if tick % 2 == 1 and dev.imu_mode != mp.ImuMode.NONE:
                n = dev.imu_sent
                dev.imu_sent += 1
                if not dev.link.lose_imu(n) and mp.IMU_DATA_CHAR in self._callbacks:
                    send(mp.IMU_DATA_CHAR, imu_packet(n, buzz=dev.vibrating(t_next)))
            tick += 1


class FakeScanner:
    """``BleakScanner.discover(timeout, return_adv=True)`` over fake armbands."""

    def __init__(self, devices: Iterable[FakeMyoPeripheral]):
        self._devices = list(devices)

    async def discover(self, timeout: float = 5.0, *, return_adv: bool = False, **kwargs):
        from bleak.backends.device import BLEDevice
        from bleak.backends.scanner import AdvertisementData

        await asyncio.sleep(min(timeout, 0.01))
        out = {}
        for d in self._devices:
            if not d.available:
                continue
            dev = BLEDevice(d.address, d.name, None)
            adv = AdvertisementData(d.name, {}, {}, [mp.CONTROL_SERVICE], None, -60, ())
            out[d.address] = (dev, adv)
        return out if return_adv else [v[0] for v in out.values()]


def _bleak_error(msg: str) -> Exception:
    try:
        from bleak.exc import BleakError
    except ImportError:  # pragma: no cover - bleak is in the devices extra
        return RuntimeError(msg)
    return BleakError(msg)
