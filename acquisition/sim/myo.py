"""A simulated MYO armband that speaks the MYO's wire protocol.

The trace is made by a pure, seeded function (:func:`simulate_myo`): the armband samples
EMG at 200 Hz and IMU at 50 Hz on its own crystal (``drift_ppm`` fast or slow against the
host), packs EMG two samples per 16-byte notification round-robin over the four EMG
characteristics and IMU into 20-byte notifications (``myo_protocol.encode_*``), and the
BLE link delivers them in bursts at connection events, ``offset_ms`` after sampling at
the earliest, plus receipt jitter, with packets lost at random (and in runs). The
threaded :class:`SimMyo` replays that trace in real time, parses every notification with
``myo_protocol.parse_*`` exactly as the BLE driver does, and stamps the host clock at
receipt. Ground truth (true host time of every sample) is kept for tests and benches.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass, field

import numpy as np

from acquisition.devices.base import (
    BiosignalSource,
    DeviceError,
    DeviceStats,
    EmgPacket,
    ImuPacket,
    ReaderThread,
    host_now_ns,
)
from acquisition.drivers import myo_protocol as mp


@dataclass
class MyoSimParams:
    offset_ms: float = 37.0  # earliest delivery after sampling (transport latency)
    drift_ppm: float = 50.0  # armband crystal runs this much fast (+) or slow (-)
    jitter_ms: float = 2.0  # host receipt jitter (half-normal scale)
    loss: float = 0.01  # probability a notification is lost
    loss_run: float = 0.2  # probability a lost packet is followed by another lost one
    conn_interval_ms: float = 7.5  # mean time between BLE deliveries: packets arrive in bursts
    skip_event: float = 0.05  # probability a connection event carries nothing (longer bursts)
    max_per_event: int = 6
    fail_after_s: float | None = None  # stop notifying (armband out of range) after this
    emg_amplitude: float = 30.0


@dataclass
class MyoTrace:
    """Everything the simulated armband sent and what the host received, in host ns."""

    emg_bytes: list[bytes]
    emg_char: np.ndarray  # characteristic 0..3 of each packet
    emg_true_ns: np.ndarray  # (n_packets, 2) true host time of each sample
    emg_receipt_ns: np.ndarray  # receipt time (int64; -1 where lost)
    emg_lost: np.ndarray  # bool
    imu_bytes: list[bytes]
    imu_true_ns: np.ndarray
    imu_receipt_ns: np.ndarray
    imu_lost: np.ndarray
    params: MyoSimParams = field(default_factory=MyoSimParams)


def _deliver(ready_ns: np.ndarray, lost: np.ndarray, p: MyoSimParams, rng, t0_ns: int) -> np.ndarray:
    """Receipt time of each packet under BLE connection events (bursty), -1 where lost."""
    ci = p.conn_interval_ms * 1e6
    phase = rng.uniform(0, ci)
    out = np.full(ready_ns.size, -1, dtype=np.int64)
    order = np.flatnonzero(~lost)
    if order.size == 0:
        return out
    ev = t0_ns + phase
    k = 0
    last = -np.inf
    while k < order.size:
        # the host sees batches at irregular times (radio retries, host stack scheduling)
        ev_next = ev + ci * rng.uniform(0.5, 1.5)
        if rng.random() < p.skip_event:
            ev = ev_next
            continue
        n = 0
        while k < order.size and n < p.max_per_event and ready_ns[order[k]] <= ev:
            r = ev + abs(rng.normal(0, p.jitter_ms * 1e6))
            last = max(last, r)  # one notification callback thread: receipts stay in order
            out[order[k]] = int(last)
            k += 1
            n += 1
        if k < order.size and ready_ns[order[k]] > ev_next:
            # jump straight to the event that can carry the next packet
            ev = ready_ns[order[k]] + rng.uniform(0, ci)
        else:
            ev = ev_next
    return out


def _lost_mask(n: int, p: MyoSimParams, rng) -> np.ndarray:
    lost = np.zeros(n, dtype=bool)
    u = rng.random(n)
    for i in range(n):
        lost[i] = u[i] < (p.loss_run if i and lost[i - 1] else p.loss)
    return lost


def simulate_myo(duration_s: float, params: MyoSimParams | None = None, seed: int = 0,
                 t0_ns: int = 0, start_packet: int = 0) -> MyoTrace:
    """A deterministic trace of ``duration_s`` seconds of armband output (see module doc)."""
    p = params or MyoSimParams()
    rng = np.random.default_rng(seed)
    scale = 1.0 / (1.0 + p.drift_ppm * 1e-6)  # host seconds per device second
    offset = p.offset_ms * 1e6
    # EMG: packet j holds samples 2j, 2j+1; it is ready when its second sample is taken
    n_emg = int(duration_s * mp.EMG_RATE_HZ / 2)
    j = np.arange(start_packet, start_packet + n_emg)
    s_period = 1e9 / mp.EMG_RATE_HZ * scale
    true = t0_ns + np.stack([2 * j, 2 * j + 1], axis=1) * s_period
    t = true[:, 0] / 1e9
    ch = np.arange(8)
    wave = p.emg_amplitude * np.sin(2 * np.pi * (7 + ch)[None, :] * t[:, None] / 10.0)
    emg = np.stack([wave + rng.normal(0, 8, wave.shape), wave + rng.normal(0, 8, wave.shape)], axis=1)
    emg_bytes = [mp.encode_emg(e) for e in emg]
    emg_lost = _lost_mask(n_emg, p, rng)
    emg_receipt = _deliver(true[:, 1] + offset, emg_lost, p, rng, t0_ns)
    # IMU: one sample per notification
    n_imu = int(duration_s * mp.IMU_RATE_HZ)
    i0 = int(round(start_packet * 2 * mp.IMU_RATE_HZ / mp.EMG_RATE_HZ))
    i = np.arange(i0, i0 + n_imu)
    imu_true = t0_ns + i * (1e9 / mp.IMU_RATE_HZ) * scale
    ang = imu_true / 1e9 * 0.5
    imu_bytes = [
        mp.encode_imu([np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)],
                      [0.0, np.sin(a) * 0.1, 1.0], [0.0, 0.0, 28.6 * np.cos(a)])
        for a in ang
    ]
    imu_lost = _lost_mask(i.size, p, rng)
    imu_receipt = _deliver(imu_true + offset, imu_lost, p, rng, t0_ns)
    return MyoTrace(emg_bytes, (j % 4).astype(np.int64), true.astype(np.int64), emg_receipt,
                    emg_lost, imu_bytes, imu_true.astype(np.int64), imu_receipt, imu_lost, p)


class SimMyo(ReaderThread, BiosignalSource):
    """A MYO in software: replays :func:`simulate_myo` in real time through the wire format.

    ``truth()`` gives the true host time of every generated EMG sample (by packet index)
    so a test can check the recorder's corrected timestamps.
    """

    def __init__(self, name: str = "myo", params: MyoSimParams | None = None, seed: int = 0,
                 queue_size: int = 2048, block_s: float = 1.0):
        self.name = name
        self.params = params or MyoSimParams()
        self.seed = seed
        self.block_s = block_s
        self._emg: queue.Queue[EmgPacket] = queue.Queue(maxsize=queue_size)
        self._imu: queue.Queue[ImuPacket] = queue.Queue(maxsize=queue_size)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._stats = DeviceStats()
        self.t0_ns = 0
        self.traces: list[MyoTrace] = []
        self.vibrations: list[int] = []
        self.error: str | None = None

    # -- Device -------------------------------------------------------------------------
    def connect(self) -> None:
        self._start_reader()

    def close(self) -> None:
        self._stop_reader()

    def info(self) -> dict[str, str]:
        p = self.params
        return {"name": self.name, "class": type(self).__name__, "model": "Thalmic MYO (simulated)",
                "serial": f"sim-{self.seed:04d}", "firmware": "1.5.1970 (simulated)",
                "emg_mode": "raw", "emg_rate_hz": "200", "imu_rate_hz": "50",
                "sim_offset_ms": str(p.offset_ms), "sim_drift_ppm": str(p.drift_ppm),
                "sim_jitter_ms": str(p.jitter_ms), "sim_loss": str(p.loss)}

    def stats(self) -> DeviceStats:
        return self._stats

    def read_emg(self, timeout: float | None = None) -> EmgPacket | None:
        try:
            return self._emg.get(timeout=timeout) if timeout else self._emg.get_nowait()
        except queue.Empty:
            return None

    def read_imu(self, timeout: float | None = None) -> ImuPacket | None:
        try:
            return self._imu.get(timeout=timeout) if timeout else self._imu.get_nowait()
        except queue.Empty:
            return None

    def vibrate(self, duration: str = "short") -> None:
        mp.parse_command(mp.cmd_vibrate(mp.VibrationType[duration.upper()]))
        self.vibrations.append(host_now_ns())

    def queue_depth(self) -> int:
        return self._emg.qsize() + self._imu.qsize()

    # -- ground truth -------------------------------------------------------------------
    def truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(emg true sample times (n,2), emg lost mask, imu true times, imu lost mask),
        concatenated over every generated block, indexed by packet number from connect."""
        if not self.traces:
            z = np.zeros(0, dtype=np.int64)
            return z.reshape(0, 2), z.astype(bool), z, z.astype(bool)
        return (np.concatenate([t.emg_true_ns for t in self.traces]),
                np.concatenate([t.emg_lost for t in self.traces]),
                np.concatenate([t.imu_true_ns for t in self.traces]),
                np.concatenate([t.imu_lost for t in self.traces]))

    # -- reader thread ------------------------------------------------------------------
    def _put(self, q: queue.Queue, item) -> None:
        try:
            q.put_nowait(item)
        except queue.Full:
            self._stats.dropped_queue_full += 1

    def _run(self) -> None:
        """Generate the trace block by block (so memory stays flat) and replay it."""
        p = self.params
        block = 0
        per_block = int(round(self.block_s * mp.EMG_RATE_HZ / 2))
        while not self._stop.is_set():
            # one continuous device clock: the block's first packet follows the last one
            tr = simulate_myo(self.block_s, p, seed=self.seed * 100003 + block,
                              t0_ns=self.t0_ns, start_packet=block * per_block)
            self.traces.append(tr)
            events = [(int(r), 0, k) for k, r in enumerate(tr.emg_receipt_ns) if r >= 0]
            events += [(int(r), 1, k) for k, r in enumerate(tr.imu_receipt_ns) if r >= 0]
            events.sort()
            for r, kind, k in events:
                if p.fail_after_s is not None and r - self.t0_ns > p.fail_after_s * 1e9:
                    self.error = f"{self.name}: armband stopped notifying (simulated link loss)"
                    self._stats.disconnects += 1
                    return
                delay = (r - host_now_ns()) / 1e9
                if delay > 0 and self._stop.wait(delay):
                    return
                host = host_now_ns()  # the stamp a real notification callback takes
                if kind == 0:
                    data = tr.emg_bytes[k]
                    samples = mp.parse_emg(data)
                    pkt_no = block * per_block + k
                    self._put(self._emg, EmgPacket(samples, host, int(pkt_no % 4)))
                else:
                    q, a, g = mp.parse_imu(tr.imu_bytes[k])
                    self._put(self._imu, ImuPacket(q, a, g, host))
                self._stats.received += 1
            block += 1


def check_open(dev: SimMyo) -> None:
    if dev.error:
        raise DeviceError(dev.error)
