"""The MYO driver against a fake armband at the bleak boundary (client_factory/scanner)."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from acquisition.devices.base import DeviceError
from acquisition.drivers import myo_protocol as mp
from acquisition.drivers.myo import MyoArmband, MyoConfig, scan_myos_sync
from acquisition.emulators.myo_ble import FakeMyoPeripheral, LinkPattern, VirtualClock, emg_packet

SETUP = [b"\x09\x01\x01", b"\x01\x03\x03\x01\x00"]  # never sleep, raw EMG + IMU data, no classifier


def _collect_emg(band, seconds):
    out = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        p = band.read_emg(timeout=0.05)
        if p is not None:
            out.append(p)
    return out


def _packet_numbers(packets, dev):
    """Which fake packet number each received packet is (by its bytes: the signal is unique)."""
    table = {emg_packet(n): n for n in range(dev.emg_sent + 8)}
    return [table[mp.encode_emg(p.samples)] for p in packets]


def _assert_seq_follows(packets, nums):
    """The driver's sequence numbers follow the armband's packet numbers, modulo 4.

    Live streams are stamped with real receipt times, so on a starved CPU a long delivery delay
    can be read as lost rounds of four; the round-robin index still makes every error a
    multiple of 4, whatever the machine's load. Exact counts are checked with scripted receipt
    times (the replay tests below)."""
    assert all(b.seq > a.seq for a, b in zip(packets, packets[1:], strict=False))
    for p, n in zip(packets, nums, strict=True):
        err = (p.seq - packets[0].seq) - (n - nums[0])
        assert err % 4 == 0, (p.seq, n, err)


@pytest.fixture
def band_and_dev():
    made = []

    def make(link=None, **cfg):
        dev = FakeMyoPeripheral(link=link)
        band = MyoArmband(MyoConfig(address=dev.address, **cfg), client_factory=dev.client)
        made.append(band)
        return band, dev

    yield make
    for b in made:
        b.close()


def test_connect_reads_info_and_sends_exact_setup(band_and_dev):
    band, dev = band_and_dev()
    band.connect()
    assert band.is_connected and band.link_up
    assert dev.commands == SETUP
    assert dev.sleep_mode == mp.SleepMode.NEVER_SLEEP and dev.emg_mode == mp.EmgMode.SEND_EMG_RAW
    info = band.info()
    assert info["firmware"] == "1.5.1970 (hw rev 2)"
    assert info["serial"] == "c8:2f:84:e5:88:1b"
    assert info["battery_percent"] == "87" and band.battery_percent() == 87


def test_emg_and_imu_bytes_arrive_parsed_in_order(band_and_dev):
    band, dev = band_and_dev()
    band.connect()
    packets = _collect_emg(band, 0.5)
    imu = []
    while (p := band.read_imu(timeout=0)) is not None:
        imu.append(p)
    assert len(packets) >= 20 and len(imu) >= 10
    nums = _packet_numbers(packets, dev)
    assert nums == list(range(nums[0], nums[0] + len(nums)))  # nothing lost, in order
    _assert_seq_follows(packets, nums)
    assert [p.characteristic for p in packets] == [n % 4 for n in nums]
    assert all(p.samples.dtype == np.int8 and p.samples.shape == (2, 8) for p in packets)
    q = imu[0].quaternion
    assert abs(np.linalg.norm(q) - 1) < 1e-3 and imu[0].accel_g.tolist() == [0.0, 0.0, 1.0]
    assert imu[0].gyro_dps[2] == pytest.approx(28.6, abs=1 / 16)
    assert band.stats().extra["lost_emg"] % 4 == 0


def test_lost_notifications_are_counted_and_sequence_kept(band_and_dev):
    drops = {10, 11, 25, 40, 41, 42}  # gaps of 2, 1 and 3 notifications
    band, dev = band_and_dev(link=LinkPattern(drop_emg=drops))
    band.connect()
    packets = _collect_emg(band, 0.75)
    nums = _packet_numbers(packets, dev)
    assert not drops & set(nums) and {9, 12, 24, 26, 39, 43} <= set(nums)
    _assert_seq_follows(packets, nums)
    lost = [g.missing % 4 for g in band.gaps() if g.kind == "lost" and g.stream.endswith("/emg")]
    assert [n for n in lost if n] == [2, 1, 3]
    assert band.stats().extra["lost_emg"] % 4 == 6 % 4
    events = [e for e in band.events() if e["type"] == "device_gap"]
    assert len(events) == len(band.gaps())


def test_burst_losses_longer_than_the_round_robin(band_and_dev):
    band, dev = band_and_dev(link=LinkPattern(burst_every=40, burst_len=9))
    band.connect()
    packets = _collect_emg(band, 1.0)
    nums = _packet_numbers(packets, dev)
    true_lost = len([n for n in dev.emg_lost if nums[0] < n < nums[-1]])
    assert true_lost >= 9
    counted = band.stats().extra["lost_emg"]
    assert counted % 4 == true_lost % 4  # exact magnitudes: see the replay tests
    _assert_seq_follows(packets, nums)
    # whatever was lost, every packet that arrived carries its own samples
    assert [p.characteristic for p in packets] == [n % 4 for n in nums]


def test_reconnects_after_a_drop_and_records_the_gap(band_and_dev):
    band, dev = band_and_dev(reconnect_backoff_s=0.05, reconnect_max_backoff_s=0.2)
    band.connect()
    before = _collect_emg(band, 0.3)
    dev.available = False
    dev.disconnect_now()
    time.sleep(0.4)
    assert band.is_connected and not band.link_up  # still open: reconnecting, not failed
    dev.available = True
    assert band.wait_connected(5)
    after = _collect_emg(band, 0.3)
    assert before and after
    assert dev.connections == 2
    assert dev.commands == SETUP + SETUP  # modes set again: the armband forgot them
    gap = [g for g in band.gaps() if g.kind == "disconnect"]
    assert len(gap) == 1 and (gap[0].time_ns - gap[0].start_ns) / 1e9 >= 0.4
    packets = before + after
    nums = _packet_numbers(packets, dev)
    jumps = [b - a for a, b in zip(nums, nums[1:], strict=False)]
    at = jumps.index(max(jumps))  # the packets either side of the drop
    missed = jumps[at] - 1
    assert missed >= 30  # the armband kept sampling for ~0.4 s nobody heard
    seq_jump = packets[at + 1].seq - packets[at].seq - 1
    assert gap[0].missing == seq_jump
    assert seq_jump % 4 == missed % 4 and seq_jump >= 30
    assert band.stats().disconnects == 1
    kinds = [e["type"] for e in band.events()]
    assert kinds.index("device_disconnected") < kinds.index("device_reconnected")
    assert "last_error" in band.stats().extra  # the failed attempts while it was away


def test_vibrate_and_close_send_exact_bytes(band_and_dev):
    band, dev = band_and_dev()
    band.connect()
    ack = band.vibrate("short")
    band.vibrate("long")
    assert dev.commands[-2:] == [b"\x03\x01\x01", b"\x03\x01\x03"]
    assert dev.vibrations == [1, 3]
    ev = [e for e in band.events() if e["type"] == "vibrate"]
    assert ev[0]["ack_ns"] == ack and ev[0]["sent_ns"] <= ack
    with pytest.raises(ValueError, match="short, medium or long"):
        band.vibrate("forever")
    band.close()
    assert dev.commands[-2:] == [b"\x01\x03\x00\x00\x00", b"\x09\x01\x00"]  # streaming off, may sleep
    assert not band.is_connected
    band.close()  # twice is fine
    with pytest.raises(DeviceError, match="not connected"):
        band.vibrate()


def test_gives_up_after_the_configured_time(band_and_dev):
    band, dev = band_and_dev(reconnect_backoff_s=0.02, reconnect_max_backoff_s=0.05, reconnect_give_up_s=0.3)
    band.connect()
    dev.available = False
    dev.disconnect_now()
    deadline = time.monotonic() + 3
    while band.error is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not band.is_connected
    assert "MYO 'myo': the link dropped and the armband did not come back within 0.3 s" in band.error


def test_bounded_queue_keeps_newest(band_and_dev):
    band, dev = band_and_dev(queue_size=8)
    band.connect()
    time.sleep(0.3)
    got = [band.read_emg(timeout=0) for _ in range(10)]
    got = [g for g in got if g is not None]
    assert 8 <= len(got) <= 10
    assert band.stats().dropped_queue_full > 0


def test_scan_by_name_and_not_found():
    dev = FakeMyoPeripheral(name="Myo Lab 2")
    band = MyoArmband(MyoConfig(device_name="Myo Lab 2", scan_timeout_s=0.1), client_factory=dev.client,
                      scanner=dev.scanner())
    band.connect()
    try:
        assert band.info()["address"] == dev.address
    finally:
        band.close()
    lost = MyoArmband(MyoConfig(name="arm", device_name="Other", scan_timeout_s=0.1),
                      client_factory=dev.client, scanner=dev.scanner())
    with pytest.raises(DeviceError, match=r"MYO 'arm': no armband named 'Other' found.*set `address`"):
        lost.connect()


def test_unreachable_armband_is_a_clear_error():
    dev = FakeMyoPeripheral()
    dev.available = False
    band = MyoArmband(MyoConfig(name="arm", address=dev.address), client_factory=dev.client)
    with pytest.raises(DeviceError, match=r"MYO 'arm': C8:2F\S* was not found by the host.*Wake it"):
        band.connect()
    assert not band.is_connected


def test_no_bluetooth_stack_is_reported_without_traceback():
    def factory(*a, **k):  # what bleak does on Linux when BlueZ's D-Bus socket is missing
        raise FileNotFoundError(2, "No such file or directory")

    band = MyoArmband(MyoConfig(name="arm", address="C8:2F:84:E5:88:1B"), client_factory=factory)
    with pytest.raises(DeviceError, match="MYO 'arm': no Bluetooth adapter"):
        band.connect()


@pytest.mark.skipif(os.path.exists("/run/dbus/system_bus_socket") or os.path.exists("/var/run/dbus/system_bus_socket"),
                    reason="this machine has a D-Bus system bus, so it may have a real Bluetooth adapter")
def test_real_bleak_scan_without_adapter_says_so():
    with pytest.raises(DeviceError, match="^no Bluetooth adapter"):
        scan_myos_sync(timeout=0.5)


def test_scan_works_inside_a_running_event_loop():
    """Jupyter and Playwright's sync API keep a loop running in the main thread; a plain
    asyncio.run() would fail there with 'cannot be called from a running event loop'."""
    import asyncio

    fake = FakeMyoPeripheral()

    async def inside_a_loop():
        return scan_myos_sync(timeout=0.2, scanner=fake.scanner())

    # run the loop on a thread of its own: this test must not depend on whether the test
    # session itself (e.g. the browser tests' Playwright) already runs one here
    import threading

    found: list = []
    t = threading.Thread(target=lambda: found.extend(asyncio.run(inside_a_loop())))
    t.start()
    t.join(10)
    assert [r.address for r in found] == [fake.address]


# -- scripted receipt times: exact loss accounting ---------------------------------------
P = 10_000_000  # one EMG notification period (ns)


def _replay(script, **cfg):
    clock = VirtualClock()
    dev = FakeMyoPeripheral(speed=0)
    band = MyoArmband(MyoConfig(address=dev.address, first_packet_timeout_s=0, **cfg), client_factory=dev.client, clock=clock)
    band.connect()
    try:
        dev.replay(band._loop, script, clock)
        got = _collect_emg(band, 0.15)  # also lets a held last packet resolve
        return band, got, dev
    finally:
        band.close()


def test_replay_losses_and_bursts_are_counted_exactly():
    lost = {10, 11, 25, 40, 41, 42, 43, 44, 45, 46, 47, 48, 60, 61, 62, 63}  # 2, 1, 9 and 4 in a row
    script = [(n * P + (n * 7919 % 13) * P // 10, n) for n in range(80) if n not in lost]  # ±1 period jitter
    band, got, dev = _replay(script)
    assert [p.seq for p in got] == [n for _t, n in script]
    assert [g.missing for g in band.gaps() if g.kind == "lost" and g.stream.endswith("/emg")] == [2, 1, 9, 4]
    assert band.stats().extra["lost_emg"] == len(lost) and band.stats().extra.get("stalls", 0) == 0


def test_replay_a_delivery_stall_is_not_counted_as_loss():
    """The link holds packets back 45 ms and delivers them at once, in order: the first late
    packet alone looks like a lost round of four; the bunching behind it says it was a stall."""
    script = [(n * P, n) for n in range(20)]
    script += [(20 * P + 45 * P // 10 + k * 50_000, 20 + k) for k in range(5)]  # bunched
    script += [(n * P, n) for n in range(25, 40)]
    band, got, dev = _replay(script)
    assert [p.seq for p in got] == list(range(40))
    assert band.stats().extra["lost_emg"] == 0 and band.stats().extra["stalls"] == 1
    # the same late arrival followed by on-time packets is a real lost round of four
    script = [(n * P, n) for n in range(20)] + [(n * P, n) for n in range(24, 40)]
    band, got, dev = _replay(script)
    assert [p.seq for p in got] == list(range(20)) + list(range(24, 40))
    assert band.stats().extra["lost_emg"] == 4


def test_replay_connection_interval_batches_with_a_lost_round():
    """Packets delivered three at a time every 30 ms (a long BLE connection interval), with a
    round of four lost in the middle: every interval looks irregular, the count is still exact."""
    ci = 3 * P
    lost = set(range(31, 35))
    script = [((n // 3 + 1) * ci + (n % 3) * 20_000, n) for n in range(72) if n not in lost]
    band, got, dev = _replay(script)
    assert [p.seq for p in got] == [n for _t, n in script]
    assert band.stats().extra["lost_emg"] == 4


def test_replay_a_long_host_stall_is_not_counted_as_loss():
    """The host stops reading for 0.8 s and BlueZ hands the 80 queued notifications over
    at once (20 us apart): the whole backlog is one clump, later than any hold of a few
    packets; only the packets after it tell a stall from lost rounds."""
    script = [(n * P, n) for n in range(20)]
    script += [(100 * P + k * 20_000, 20 + k) for k in range(80)]  # the backlog, in order
    script += [(n * P, n) for n in range(101, 130)]  # on time again
    band, got, dev = _replay(script)
    assert [p.seq for p in got] == [n for _t, n in script]
    assert band.stats().extra["lost_emg"] == 1 and band.stats().extra["stalls"] == 1
