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
    DeviceStats,
    EmgPacket,
    ImuPacket,
    ReaderThread,
    drain,
    host_now_ns,
)
from acquisition.devices.health import BatteryWatch
from acquisition.drivers import myo_protocol as mp
from acquisition.drivers.ringqueue import DropOldestQueue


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
    # the link drops at this time (s after connect) for link_drop_s, then comes back, as the
    # driver's reconnect does: device_disconnected / device_reconnected events and a gap
    link_drop_at_s: float | None = None
    link_drop_s: float = 1.0
    emg_amplitude: float = 30.0
    # -- host and link stresses (all off by default: the trace above is unchanged) ------
    # BLE connection events every ``conn_interval_ms`` exactly (7.5, 15, 30 ms), shared by
    # EMG and IMU, at most ``max_per_event`` notifications each (instead of irregular batches)
    quantised: bool = False
    # the host stops reading now and then (GC, swap, a busy core): BlueZ queues what comes in
    # and hands every queued notification over in one burst when the process reads again
    stall_every_s: float | None = None  # mean time between stalls (exponential)
    stall_s: tuple[float, float] = (0.1, 1.0)  # stall length, uniform in this range
    # heavy-tailed host latency on top of the jitter: with probability ``tail_prob`` a
    # notification is late by a lognormal (median ``tail_ms``, log-sd ``tail_sigma``) or
    # Pareto (scale ``tail_ms``, shape 1/``tail_sigma``) delay; later ones queue behind it
    tail: str | None = None  # None | "lognormal" | "pareto"
    tail_prob: float = 0.05
    tail_ms: float = 5.0
    tail_sigma: float = 1.0
    tail_max_ms: float = 500.0
    # runs of lost packets on top of ``loss``/``loss_run``: a run starts with this
    # probability per packet, its length uniform in ``loss_burst_len`` (inclusive)
    loss_burst: float = 0.0
    loss_burst_len: tuple[int, int] = (2, 12)
    burst_spacing_us: float = 20.0  # the host's hand-over of one notification: the least time between two receipts
    # the battery: its level at connect and how fast streaming drains it (assumed: a MYO streams
    # raw EMG for about six hours from full); read on the driver's schedule, never more often
    battery_percent: float = 87.0
    battery_drain_per_h: float = 15.0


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

    def received(self, stream: str = "emg") -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
        """Ground truth of what the host got, in arrival order: (receipt ns, characteristic
        (EMG) or None (IMU), true packet index, true host time of the packet (EMG: its
        second sample, when it is complete))."""
        if stream == "emg":
            rec = self.emg_receipt_ns >= 0
            r, ch, true = self.emg_receipt_ns[rec], self.emg_char[rec], self.emg_true_ns[rec][:, 1]
        else:
            rec = self.imu_receipt_ns >= 0
            r, ch, true = self.imu_receipt_ns[rec], None, self.imu_true_ns[rec]
        idx = np.flatnonzero(rec)
        o = np.argsort(r, kind="stable")
        return r[o], None if ch is None else ch[o], idx[o], true[o]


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
    if p.loss_burst > 0:
        starts = np.flatnonzero(rng.random(n) < p.loss_burst)
        lens = rng.integers(p.loss_burst_len[0], p.loss_burst_len[1] + 1, starts.size)
        for a, k in zip(starts, lens, strict=True):
            lost[a:a + k] = True
    return lost


def _deliver_quantised(ready: list[np.ndarray], lost: list[np.ndarray], p: MyoSimParams, rng,
                       t0_ns: int) -> list[np.ndarray]:
    """Receipt times when every notification (of every stream, in the order they became
    ready) rides the next BLE connection event, exactly ``conn_interval_ms`` apart."""
    ci = p.conn_interval_ms * 1e6
    r_all = np.concatenate([r[~m] for r, m in zip(ready, lost, strict=True)])
    src = np.concatenate([np.full(int((~m).sum()), k) for k, m in enumerate(lost)])
    pos = np.concatenate([np.flatnonzero(~m) for m in lost])
    order = np.argsort(r_all, kind="stable")
    ev0 = t0_ns + rng.uniform(0, ci)
    rec = np.empty(order.size)
    ev = -1
    n_in = 0
    for k in order:
        e = max(ev, int(np.ceil((r_all[k] - ev0) / ci)))
        if e == ev and n_in >= p.max_per_event:
            e += 1
        while rng.random() < p.skip_event:  # nothing got through in this event
            e += 1
        if e != ev:
            ev, n_in = e, 0
        n_in += 1
        rec[k] = ev0 + e * ci
    out = [np.full(r.size, -1, dtype=np.int64) for r in ready]
    for k in range(len(ready)):
        m = src == k
        out[k][pos[m]] = rec[m].astype(np.int64)
    return out


def _host_side(receipts: list[np.ndarray], p: MyoSimParams, rng, t0_ns: int,
               duration_s: float, ready: list[np.ndarray] | None = None) -> list[np.ndarray]:
    """What the host adds to the link's delivery times, over all streams together (one
    callback thread: receipts stay in order): jitter (quantised mode), a heavy latency
    tail, and stalls after which the whole backlog arrives in one burst. Notifications of
    one connection event are handed over in the order they became ready (``ready``: the
    armband's link-layer queue is one FIFO)."""
    src = np.concatenate([np.full(int((r >= 0).sum()), k) for k, r in enumerate(receipts)])
    pos = np.concatenate([np.flatnonzero(r >= 0) for r in receipts])
    t = np.concatenate([r[r >= 0] for r in receipts]).astype(np.float64)
    if ready is not None:
        rd = np.concatenate([np.asarray(q, dtype=np.float64)[r >= 0] for q, r in zip(ready, receipts, strict=True)])
        order = np.lexsort((rd, t))
    else:
        order = np.argsort(t, kind="stable")
    t, src, pos = t[order], src[order], pos[order]
    if p.quantised:
        t = t + np.abs(rng.normal(0, p.jitter_ms * 1e6, t.size))
    if p.tail:
        hit = rng.random(t.size) < p.tail_prob
        if p.tail == "lognormal":
            d = p.tail_ms * np.exp(p.tail_sigma * rng.normal(size=t.size))
        elif p.tail == "pareto":
            d = p.tail_ms * (1.0 + rng.pareto(1.0 / p.tail_sigma, t.size))
        else:
            raise ValueError(f"tail must be lognormal or pareto, not {p.tail!r}")
        t = t + np.where(hit, np.minimum(d, p.tail_max_ms), 0.0) * 1e6
    t = np.maximum.accumulate(t)
    if p.stall_every_s:
        at = t0_ns + rng.uniform(0, p.stall_every_s) * 1e9
        end_t = t0_ns + (duration_s + 2) * 1e9
        while at < end_t:
            b = at + rng.uniform(*p.stall_s) * 1e9
            m = (t >= at) & (t < b)
            t[m] = b + np.arange(int(m.sum())) * p.burst_spacing_us * 1e3
            t = np.maximum.accumulate(t)
            at = b + rng.exponential(p.stall_every_s) * 1e9
    # one callback at a time, each stamped as it starts: a notification that reached the host
    # while the one before was still being handed over waits for it, so no two receipts are
    # the same instant and their order is the link's (what the driver's subscription gets:
    # BlueZ emits each notification's PropertiesChanged at once, in arrival order, and the
    # callbacks run one by one on the event loop). ``burst_spacing_us`` is that hand-over time,
    # the rate at which a stall's backlog comes too.
    gap = p.burst_spacing_us * 1e3 * np.arange(t.size)
    t = np.maximum.accumulate(t - gap) + gap
    out = [np.full(r.size, -1, dtype=np.int64) for r in receipts]
    for k in range(len(receipts)):
        m = src == k
        out[k][pos[m]] = t[m].astype(np.int64)
    return out


def simulate_myo(duration_s: float, params: MyoSimParams | None = None, seed: int = 0,
                 t0_ns: int = 0, start_packet: int = 0, *,
                 imu_lost: np.ndarray | None = None) -> MyoTrace:
    """A deterministic trace of ``duration_s`` seconds of armband output (see module doc).

    ``imu_lost`` is an analysis hook, off by default (``None``: the trace is unchanged, bit
    for bit): a bool mask, one entry per IMU packet, that replaces the IMU loss pattern the
    seed drew, every random draw staying the same (the seed's own mask is still drawn, so
    everything after it is too). With it, "the same run, but IMU packet 12 lost instead of
    13" can be simulated to ask whether the host could tell the two apart
    (:func:`acquisition.sim.oracle.imu_swap_bound`). It adds nothing the device can do:
    :class:`SimMyo` never passes it.
    """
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
    emg_receipt = None if p.quantised else _deliver(true[:, 1] + offset, emg_lost, p, rng, t0_ns)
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
    drawn = _lost_mask(i.size, p, rng)
    if imu_lost is None:
        imu_lost = drawn
    else:
        imu_lost = np.asarray(imu_lost, dtype=bool).copy()
        if imu_lost.shape != drawn.shape:
            raise ValueError(f"imu_lost must have one entry per IMU packet ({drawn.size}), not {imu_lost.shape}")
    if p.quantised:
        emg_receipt, imu_receipt = _deliver_quantised([true[:, 1] + offset, imu_true + offset],
                                                      [emg_lost, imu_lost], p, rng, t0_ns)
    else:
        imu_receipt = _deliver(imu_true + offset, imu_lost, p, rng, t0_ns)
    if p.quantised or p.tail or p.stall_every_s:
        emg_receipt, imu_receipt = _host_side([emg_receipt, imu_receipt], p, rng, t0_ns, duration_s,
                                              [true[:, 1] + offset, imu_true + offset])
    return MyoTrace(emg_bytes, (j % 4).astype(np.int64), true.astype(np.int64), emg_receipt,
                    emg_lost, imu_bytes, imu_true.astype(np.int64), imu_receipt, imu_lost, p)


class SimMyo(ReaderThread, BiosignalSource):
    """A MYO in software: replays :func:`simulate_myo` in real time through the wire format.

    ``truth()`` gives the true host time of every generated EMG sample (by packet index)
    so a test can check the recorder's corrected timestamps.
    """

    def __init__(self, name: str = "myo", params: MyoSimParams | None = None, seed: int = 0,
                 queue_size: int = 2048, block_s: float = 1.0, signals=None,
                 battery: BatteryWatch | None = None, world_seed: int | None = None):
        """``battery``: when and how its battery is read and warned about (the driver's
        ``battery_poll_s`` and thresholds; default theirs)."""
        from acquisition.sim.biosignals import ApproachSignals

        self.name = name
        # what the packets hold (sim/biosignals.py: the staged approach); False = the old test
        # waves. The timing, loss and delivery of packets never depend on it.
        # the subject chooses grasps for the objects of the world the cameras show
        # (world_seed: the scenes' seed; default this device's seed)
        self.signals = (ApproachSignals(seed, world_seed=seed if world_seed is None else world_seed)
                        if signals is None else (signals or None))
        self.params = params or MyoSimParams()
        self.seed = seed
        self.block_s = block_s
        self._emg: DropOldestQueue[EmgPacket] = DropOldestQueue(queue_size)
        self._imu: DropOldestQueue[ImuPacket] = DropOldestQueue(queue_size)
        self._events: queue.Queue[dict] = queue.Queue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._stats = DeviceStats()
        self.t0_ns = 0
        self.traces: list[MyoTrace] = []
        self.vibrations: list[int] = []
        self.error: str | None = None
        self._down = False
        self._link_done = False
        self._battery = battery or BatteryWatch(name)

    # -- Device -------------------------------------------------------------------------
    def connect(self) -> None:
        if self._start_reader():
            self._read_battery(self.t0_ns)  # read at connect, as the driver does

    def close(self) -> None:
        self._stop_reader()

    def info(self) -> dict[str, str]:
        p = self.params
        return {"name": self.name, "class": type(self).__name__, "model": "Thalmic MYO (simulated)",
                "serial": f"sim-{self.seed:04d}", "firmware": "1.5.1970 (simulated)",
                "emg_mode": "raw", "emg_rate_hz": "200", "imu_rate_hz": "50",
                "sim_offset_ms": str(p.offset_ms), "sim_drift_ppm": str(p.drift_ppm),
                "sim_jitter_ms": str(p.jitter_ms), "sim_loss": str(p.loss),
                "battery_percent": "unknown" if self._battery.percent is None else f"{self._battery.percent:g}",
                "battery_source": self._battery.source}

    def stats(self) -> DeviceStats:
        return self._stats

    def read_emg(self, timeout: float | None = None) -> EmgPacket | None:
        return self._emg.get(timeout or 0)

    def read_imu(self, timeout: float | None = None) -> ImuPacket | None:
        return self._imu.get(timeout or 0)

    def events(self) -> list[dict]:
        """Link drops and returns, as the BLE driver reports them."""
        return drain(self._events)

    def vibrate(self, duration: str = "short") -> int:
        mp.parse_command(mp.cmd_vibrate(mp.VibrationType[duration.upper()]))
        now = host_now_ns()
        self.vibrations.append(now)
        if self.signals is not None:
            self.signals.cue(now)  # the buzz follows the audio cue: the subject starts to reach
        self._events.put({"type": "vibrate", "device": self.name, "duration": duration,
                          "sent_ns": now, "ack_ns": now})
        return now

    def queue_depth(self) -> int:
        return self._emg.qsize() + self._imu.qsize()

    def subject_grasp(self) -> str | None:
        """The grasp the simulated wearer chose for the staged object (ground truth: what an
        experimenter watching the reach would note; recorder.steps.ShowsGrasp)."""
        return None if self.signals is None else self.signals.grasp

    def stage(self, object_id: str, orientation: str) -> None:
        if self.signals is not None:
            self.signals.stage(object_id, orientation, host_now_ns())
        self._battery.rearm(host_now_ns())  # as the driver: a low battery warns again in each trial

    def health(self) -> dict:
        return self._battery.health()

    def battery_level(self, now_ns: int) -> float:
        """The simulated battery now: draining from ``battery_percent`` at connect."""
        p = self.params
        return max(0.0, round(p.battery_percent - p.battery_drain_per_h * (now_ns - self.t0_ns) / 3.6e12))

    def _read_battery(self, now_ns: int) -> None:
        for ev in self._battery.note(self.battery_level(now_ns), now_ns, "simulated"):
            self._events.put(ev)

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
    def _put(self, q: DropOldestQueue, item) -> None:
        if not q.put(item):  # the oldest went, as in the driver
            self._stats.dropped_queue_full += 1

    def _link(self, r: int) -> bool:
        """Whether the link is up at receipt time ``r``; emits the drop and return events."""
        p = self.params
        if p.link_drop_at_s is None or self._link_done:
            return True
        a = self.t0_ns + int(p.link_drop_at_s * 1e9)
        b = a + int(p.link_drop_s * 1e9)
        if r < a:
            return True
        if r < b:
            if not self._down:
                self._down = True
                self._stats.disconnects += 1
                self._events.put({"type": "device_disconnected", "device": self.name, "host_ns": a})
            return False
        if self._down:
            self._down = False
            self._events.put({"type": "device_reconnected", "device": self.name, "host_ns": b,
                              "attempts": 1})
            self._link_done = True  # once
        return True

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
                if not self._link(r):
                    continue
                if p.fail_after_s is not None and r - self.t0_ns > p.fail_after_s * 1e9:
                    self.error = f"{self.name}: armband stopped notifying (simulated link loss)"
                    self._stats.disconnects += 1
                    return
                delay = (r - host_now_ns()) / 1e9
                if delay > 0 and self._stop.wait(delay):
                    return
                host = host_now_ns()  # the stamp a real notification callback takes
                if self._battery.due(host):
                    self._read_battery(host)
                if kind == 0:
                    pkt_no = block * per_block + k
                    if self.signals is not None:  # content now: the cue may have come since
                        tr.emg_bytes[k] = mp.encode_emg(self.signals.emg(pkt_no, tr.emg_true_ns[k]))
                    data = tr.emg_bytes[k]
                    samples = mp.parse_emg(data)
                    self._put(self._emg, EmgPacket(samples, host, int(pkt_no % 4)))
                else:
                    if self.signals is not None:
                        tr.imu_bytes[k] = mp.encode_imu(*self.signals.imu(block * len(tr.imu_bytes) + k,
                                                                          tr.imu_true_ns[k]))
                    q, a, g = mp.parse_imu(tr.imu_bytes[k])
                    self._put(self._imu, ImuPacket(q, a, g, host))
                self._stats.received += 1
            block += 1
