"""The MYO connects whatever the host stack hides, and every real failure has its own message.

The armband is the fake at the bleak boundary (``acquisition.emulators.myo_ble``); BlueZ's
battery object is a fake BlueZ on a private ``dbus-daemon`` (real D-Bus on the wire).
"""

from __future__ import annotations

import asyncio

import pytest

from acquisition.devices.base import DeviceError
from acquisition.drivers import myo_protocol as mp
from acquisition.drivers.bluez_battery import battery_from_managed_objects, read_bluez_battery
from acquisition.drivers.myo import MyoArmband, MyoConfig
from acquisition.emulators.bluez_dbus import FakeBlueZ, dbus_daemon_available
from acquisition.emulators.myo_ble import FakeMyoPeripheral

needs_dbus = pytest.mark.skipif(not dbus_daemon_available(),
                                reason="dbus-daemon not installed (scripts/setup.sh installs it)")


@pytest.fixture
def no_system_bus(monkeypatch, tmp_path):
    """A system bus address where nothing listens: BlueZ is not there to ask."""
    monkeypatch.setenv("DBUS_SYSTEM_BUS_ADDRESS", f"unix:path={tmp_path / 'nobody'}")


@pytest.fixture
def bands():
    made = []

    def make(dev: FakeMyoPeripheral, **cfg) -> MyoArmband:
        band = MyoArmband(MyoConfig(name="arm", address=dev.address, **cfg), client_factory=dev.client)
        made.append(band)
        return band

    yield make
    for b in made:
        b.close()


def test_battery_through_gatt_when_visible(bands, no_system_bus):
    band = bands(FakeMyoPeripheral(battery=71))
    band.connect()
    assert band.info()["battery_percent"] == "71" and band.info()["battery_source"] == "gatt"
    assert band.battery_percent() == 71


@needs_dbus
def test_hidden_battery_service_is_read_from_bluez(bands, monkeypatch):
    """BlueZ 5.48+'s battery plugin hides 0x180F (bleak #393): connect must still work and
    the level comes from org.bluez.Battery1 over D-Bus."""
    dev = FakeMyoPeripheral(hide_battery_service=True)
    assert dev.services.get_characteristic(mp.BATTERY_LEVEL_CHAR) is None
    with FakeBlueZ({dev.address: 64, "AA:BB:CC:DD:EE:FF": 12}) as bz:
        monkeypatch.setenv("DBUS_SYSTEM_BUS_ADDRESS", bz.address)
        band = bands(dev)
        band.connect()
        assert band.link_up
        assert band.info()["battery_percent"] == "64"
        assert band.info()["battery_source"] == "bluez"
        bz.devices[dev.address] = 63
        assert band.battery_percent() == 63
        assert bz.calls >= 2
        assert band.read_emg(timeout=2) is not None  # and it streams


@needs_dbus
def test_bluez_without_battery1_gives_unknown(bands, monkeypatch):
    dev = FakeMyoPeripheral(hide_battery_service=True)
    with FakeBlueZ({dev.address: None}) as bz:
        monkeypatch.setenv("DBUS_SYSTEM_BUS_ADDRESS", bz.address)
        band = bands(dev)
        band.connect()
        assert band.info()["battery_percent"] == "unknown"
        assert band.battery_percent() is None


def test_hidden_battery_and_no_bluez_still_connects(bands, no_system_bus):
    band = bands(FakeMyoPeripheral(hide_battery_service=True))
    band.connect()
    assert band.link_up and band.info()["battery_percent"] == "unknown"


def test_managed_objects_lookup_is_by_address_on_any_adapter():
    objs = {"/org/bluez/hci1/dev_C8_2F": {"org.bluez.Device1": {"Address": "c8:2f:84:e5:88:1b"},
                                          "org.bluez.Battery1": {"Percentage": 55}},
            "/org/bluez/hci0": {"org.bluez.Adapter1": {}}}
    assert battery_from_managed_objects(objs, "C8:2F:84:E5:88:1B") == 55
    assert battery_from_managed_objects(objs, "11:22:33:44:55:66") is None


def test_reader_without_any_bus_answers_none(no_system_bus):
    assert asyncio.run(read_bluez_battery("C8:2F:84:E5:88:1B", timeout=1)) is None


# -- one message per failure -------------------------------------------------------------
def test_connection_refused_has_its_own_message(bands):
    dev = FakeMyoPeripheral()
    dev.refuse_connect = "[org.bluez.Error.Failed] le-connection-abort-by-local"
    band = bands(dev)
    with pytest.raises(DeviceError, match=r"MYO 'arm': the connection to C8:2F.*refused or timed out"
                                          r".*le-connection-abort-by-local.*bluetoothctl remove"):
        band.connect()
    assert not band.is_connected


def test_missing_characteristic_says_not_a_myo(bands, no_system_bus):
    band = bands(FakeMyoPeripheral(missing_chars=frozenset({mp.FIRMWARE_VERSION_CHAR})))
    with pytest.raises(DeviceError, match=r"has no firmware version characteristic.*not a MYO"):
        band.connect()


def test_missing_emg_characteristic_fails_at_subscribe(bands, no_system_bus):
    band = bands(FakeMyoPeripheral(missing_chars=frozenset({mp.EMG_DATA_CHARS[2]})))
    with pytest.raises(DeviceError, match=r"notifications did not start on EMG data 2.*does not offer it"):
        band.connect()


def test_refused_subscription_names_the_host_stack(bands, no_system_bus):
    dev = FakeMyoPeripheral()
    dev.refuse_notify = {mp.IMU_DATA_CHAR}
    band = bands(dev)
    with pytest.raises(DeviceError, match=r"notifications did not start on IMU data.*Notify acquired"):
        band.connect()


def test_data_is_subscribed_as_one_ordered_stream(bands, no_system_bus):
    """BlueZ's StartNotify (D-Bus signals in arrival order), not AcquireNotify (a socket per
    characteristic): the IMU's numbering reads where its packets sit among the EMG's."""
    dev = FakeMyoPeripheral()
    band = bands(dev)
    band.connect()
    for uuid in (*mp.EMG_DATA_CHARS, mp.IMU_DATA_CHAR):
        assert dev.subscriptions[uuid] == {"use_start_notify": True}


def test_silent_armband_fails_connect_instead_of_recording_nothing(bands, no_system_bus):
    dev = FakeMyoPeripheral()
    dev.mute = True
    band = bands(dev, first_packet_timeout_s=0.3)
    with pytest.raises(DeviceError, match=r"notifications did not start: .*no EMG packet came within 0.3 s"):
        band.connect()
    assert dev.emg_mode == mp.EmgMode.NONE or not band.is_connected


def test_old_firmware_is_refused_before_anything_else(bands, no_system_bus):
    dev = FakeMyoPeripheral(firmware=mp.FirmwareVersion(0, 9, 0, 1))
    band = bands(dev)
    with pytest.raises(DeviceError, match=r"firmware 0.9.0.*too old for raw EMG.*Myo Connect"):
        band.connect()
    assert dev.commands == []  # nothing was written to an armband we cannot use


# -- the battery through a session ----------------------------------------------------------
def _until(cond, timeout: float = 4.0) -> bool:
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return False


def test_battery_notifications_keep_the_level_current_without_polling(bands, no_system_bus):
    """The Battery Service notifies a changed level (0x2A19 is read/notify in myohw.h): with
    polling off the driver still follows a draining armband, and warns below 15 %."""
    dev = FakeMyoPeripheral(battery=16, battery_drain_per_s=2.0)
    band = bands(dev, battery_poll_s=0)
    band.connect()
    assert band.health()["battery_percent"] == 16 and band.health()["battery_source"] == "gatt"
    assert _until(lambda: (band.health()["battery_percent"] or 99) <= 13)
    low = [e for e in band.events() if e["type"] == "battery_low"]
    assert len(low) == 1 and low[0]["battery_percent"] < 15 and band.info()["battery_percent"] != "16"


@needs_dbus
def test_a_hidden_battery_is_polled_from_bluez_with_the_signal_it_has(bands, monkeypatch):
    """BlueZ owns the Battery Service (and its notifications); the driver polls Battery1 and
    takes Device1.RSSI where BlueZ has one (here: as if seen advertising)."""
    dev = FakeMyoPeripheral(hide_battery_service=True, battery=40, battery_drain_per_s=4.0)
    with FakeBlueZ({dev.address: dev.battery_level}, rssi={dev.address: -61}) as bz:
        monkeypatch.setenv("DBUS_SYSTEM_BUS_ADDRESS", bz.address)
        band = bands(dev, battery_poll_s=0.2)
        band.connect()
        first = band.health()["battery_percent"]
        assert band.health()["battery_source"] == "bluez" and band.health()["rssi_dbm"] == -61
        assert _until(lambda: band.health()["battery_percent"] <= first - 4)
        assert band.read_emg(timeout=2) is not None  # polling never held the stream up


@needs_dbus
def test_without_an_advertised_signal_the_rssi_is_unknown(bands, monkeypatch):
    dev = FakeMyoPeripheral(hide_battery_service=True)
    with FakeBlueZ({dev.address: 55}) as bz:  # connected: no longer advertising, so no RSSI
        monkeypatch.setenv("DBUS_SYSTEM_BUS_ADDRESS", bz.address)
        band = bands(dev)
        band.connect()
        assert band.health()["battery_percent"] == 55 and band.health()["rssi_dbm"] is None
