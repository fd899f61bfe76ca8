"""Clock correction and gap detection.

Why this exists: a MYO notifies EMG over BLE in bursts (several packets per connection
event, then nothing), so the host receipt time of a 200 Hz sample can be 10 ms late and
jumps around. Like pyxdf's dejitter of LabRecorder streams, we fit the *sample index*
against receipt time per unbroken segment; the line gives every sample a smooth time.
Receipt can never be earlier than the sample plus the transport latency (causality), so
the line is placed on the *lower envelope* of the receipt times, then the calibrated
latency is subtracted. The slope is fitted through the earliest receipt of each short
window (blended with the nominal rate while the segment is short), which absorbs drift.

Sample indices are not given by the MYO: it sends EMG round-robin over four BLE
characteristics, so the characteristic tells how many packets (mod 4) were lost between
two received ones, and the fitted time line resolves the multiple of four. A frame
counter (``seq``) is used as the index where a camera gives one; otherwise the index
comes from time alone.

:class:`OnlineClock` does this causally while recording, keeping the newest ``hold``
indices provisional: a host stall followed by a burst first looks like a lost run, and is
taken back when the next packets arrive "too early" for it. :func:`fit_stream` refits a
whole stream offline with the same numbering; its :class:`~dataset.clock_model.ClockModel`
(a shared format, defined in ``dataset``) is what the trial file stores as metadata.

One job per module. Pure arithmetic on arrays: :mod:`.lines` (the schedule line),
:mod:`.numbering` (the cost model and the cheapest index path, causal and offline),
:mod:`.order` (arrival-order bounds from another stream), :mod:`.joint` (the other way: the
IMU's order placing the EMG's hidden runs in a backlog), :mod:`.renumber` (the offline
renumbering), :mod:`.counters` (lost items from timestamps or a counter: every camera's
and the MYO driver's counts), :mod:`.model` (the stored model), :mod:`.offline`
(:func:`fit_stream`), :mod:`.flash` (the sync-flash check). State: :mod:`.online`
(:class:`OnlineClock`, the recorder's causal clock).
"""

from .counters import FrameNumbering, dropped_between, frame_drops, lost_between
from .flash import flash_offset_ns
from .lines import DEFAULT_MAX_GAP_S, DRIFT_LIMIT_PPM, DRIFT_PRIOR_PPM
from .offline import fit_stream
from .online import OnlineClock, online_indices

__all__ = [
    "DEFAULT_MAX_GAP_S", "DRIFT_LIMIT_PPM", "DRIFT_PRIOR_PPM", "FrameNumbering", "OnlineClock",
    "dropped_between", "fit_stream", "flash_offset_ns", "frame_drops", "lost_between", "online_indices",
]
