"""The MYO parser on byte strings built by hand from myohw.h's published layout."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from acquisition.drivers import myo_protocol as mp
from acquisition.drivers.myo import EMG_PERIOD_NS, infer_lost


def test_uuids_follow_the_myo_base():
    assert mp.CONTROL_SERVICE == "d5060001-a904-deb9-4748-2c7f4a124842"
    assert mp.COMMAND_CHAR == "d5060401-a904-deb9-4748-2c7f4a124842"
    assert mp.IMU_DATA_CHAR == "d5060402-a904-deb9-4748-2c7f4a124842"
    assert mp.EMG_DATA_CHARS == tuple(f"d5060{i}05-a904-deb9-4748-2c7f4a124842" for i in range(1, 5))
    assert [mp.emg_characteristic_index(u.upper()) for u in mp.EMG_DATA_CHARS] == [0, 1, 2, 3]
    with pytest.raises(ValueError):
        mp.emg_characteristic_index(mp.IMU_DATA_CHAR)


def test_emg_packet_is_two_samples_of_eight_int8():
    # myohw_emg_data_t: int8_t sample1[8]; int8_t sample2[8];
    raw = bytes([0, 1, 2, 3, 0x7F, 0x80, 0xFF, 0xFE, 10, 20, 30, 40, 50, 60, 70, 0x81])
    s = mp.parse_emg(raw)
    assert s.dtype == np.int8 and s.shape == (2, 8)
    assert s[0].tolist() == [0, 1, 2, 3, 127, -128, -1, -2]
    assert s[1].tolist() == [10, 20, 30, 40, 50, 60, 70, -127]
    assert mp.encode_emg(s) == raw
    for bad in (raw[:15], raw + b"\x00"):
        with pytest.raises(ValueError, match="16 bytes"):
            mp.parse_emg(bad)


def test_imu_packet_scales():
    # myohw_imu_data_t: int16 orientation w,x,y,z; accelerometer[3]; gyroscope[3] (little-endian)
    raw = struct.pack("<10h", 16384, 0, -8192, 8192, 2048, -1024, 4096, 16, -32, 1600)
    q, a, g = mp.parse_imu(raw)
    assert q.tolist() == [1.0, 0.0, -0.5, 0.5]
    assert a.tolist() == [1.0, -0.5, 2.0]  # g
    assert g.tolist() == [1.0, -2.0, 100.0]  # deg/s
    assert raw[:2] == b"\x00\x40"  # little-endian 16384
    with pytest.raises(ValueError, match="20 bytes"):
        mp.parse_imu(raw[:-1])


def test_commands_are_the_exact_bytes():
    # myohw_command_set_mode_t: header {command=0x01, payload_size=3}, emg, imu, classifier
    assert mp.cmd_set_mode(mp.EmgMode.SEND_EMG_RAW, mp.ImuMode.SEND_DATA) == b"\x01\x03\x03\x01\x00"
    assert mp.cmd_set_sleep_mode(mp.SleepMode.NEVER_SLEEP) == b"\x09\x01\x01"
    assert mp.cmd_vibrate(mp.VibrationType.SHORT) == b"\x03\x01\x01"
    assert mp.cmd_vibrate(mp.VibrationType.LONG) == b"\x03\x01\x03"
    assert mp.cmd_deep_sleep() == b"\x04\x00"
    assert mp.parse_command(b"\x01\x03\x03\x01\x00") == (1, b"\x03\x01\x00")
    with pytest.raises(ValueError, match="bad header"):
        mp.parse_command(b"\x01\x02\x03\x01\x00")


def test_firmware_and_info():
    fw = mp.parse_firmware_version(struct.pack("<4H", 1, 5, 1970, 2))
    assert (fw.major, fw.minor, fw.patch, fw.hardware_rev) == (1, 5, 1970, 2)
    assert str(fw) == "1.5.1970 (hw rev 2)"
    # myohw_fw_info_t: serial[6], unlock_pose u16, classifier type, index, has_custom, stream_indicating, sku, reserved[7]
    raw = bytes.fromhex("1b88e5842fc8") + struct.pack("<H", 0x000E) + bytes([0, 0, 0, 1, 2]) + bytes(7)
    info = mp.parse_myo_info(raw)
    assert info.serial == "c8:2f:84:e5:88:1b"
    assert (info.unlock_pose, info.stream_indicating, info.sku) == (0x000E, 1, 2)
    assert mp.encode_myo_info(info) == raw
    with pytest.raises(ValueError):
        mp.parse_myo_info(raw[:19])


@pytest.mark.parametrize(
    ("prev", "cur", "elapsed_periods", "expected"),
    [
        (None, 2, 1.0, 0),
        (0, 1, 1.0, 0),
        (3, 0, 1.0, 0),  # wraps round-robin
        (0, 2, 2.0, 1),
        (0, 3, 3.1, 2),
        (0, 0, 4.0, 3),
        (0, 3, 2.2, 2),  # early arrival (batched delivery) still resolved by the index
        (0, 1, 5.0, 4),  # same index residue, time says a whole cycle was lost
        (1, 2, 13.0, 12),
        (1, 2, 11.5, 12),  # jittered long gap: nearest count with the right residue
        (2, 1, 80.3, 78),
    ],
)
def test_infer_lost(prev, cur, elapsed_periods, expected):
    assert infer_lost(prev, cur, int(elapsed_periods * EMG_PERIOD_NS)) == expected


def test_rounds_lost_from_schedule_lateness():
    from acquisition.drivers.myo import rounds_lost

    p = EMG_PERIOD_NS
    assert rounds_lost(0) == 0  # a packet back on schedule: the gap was a delivery stall
    assert rounds_lost(1.5 * p) == 0  # normal delivery delay (BLE connection interval)
    assert rounds_lost(4 * p) == 1  # every held packet 4 periods late: a lost round of four
    assert rounds_lost(4 * p + 1.9 * p) == 1
    assert rounds_lost(8.3 * p) == 2
