"""Simulated devices that produce the real devices' wire shapes (MJPEG frames, GoPro stills
and clips, MYO BLE notifications), seeded, with the ground truth kept for tests."""
