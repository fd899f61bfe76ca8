"""Device interfaces (one per kind of source) and their implementations."""

from .base import (
    BiosignalSource,
    Device,
    DeviceError,
    EmgPacket,
    Frame,
    FrameSource,
    ImuPacket,
    ReaderThread,
    Still,
    StillSource,
    VideoClip,
)

__all__ = [
    "ReaderThread",
    "BiosignalSource",
    "Device",
    "DeviceError",
    "EmgPacket",
    "Frame",
    "FrameSource",
    "ImuPacket",
    "Still",
    "StillSource",
    "VideoClip",
]
