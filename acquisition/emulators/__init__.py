"""Emulators that speak the real devices' protocols (HTTP for the GoPro, the BLE client
interface for the MYO), so the real drivers can be tested and demonstrated without hardware."""
