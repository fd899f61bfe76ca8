"""Real device drivers: OpenCV webcam, Open GoPro HTTP, MYO over BLE (bleak)."""
