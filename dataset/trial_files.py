"""Read the static-capture stills back out of recorded trial files.

The topic names are defined here, once, for the recorder that writes them and every reader.
This is the public door from recordings to the later stages: the labelling app imports
``/eye/still`` photos and the dataset build imports ``/hand/still`` photos through it,
without knowing anything else about how a trial is written. It relies only on the file
format of DESIGN.md: a ``trial`` metadata record (session_id, object_id, orientation,
trial) and ``foxglove.CompressedImage`` messages on the still topics.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from .ids import CaptureKey

TRIAL_RECORD = "trial"  # the metadata record naming the capture
EVENTS = "/events"


def device_topic(device: str, stream: str) -> str:
    """A device stream's topic: ``/<device>/<stream>`` (``/eye/image``, ``/myo/emg``)."""
    return f"/{device}/{stream}"


def device_of(topic_name: str) -> str:
    """The device a ``/<device>/<stream>`` topic belongs to."""
    return topic_name.strip("/").split("/", 1)[0]


# the topics of the study's default roles (DESIGN.md "Recording files")
EYE_IMAGE, EYE_STILL, HAND_STILL = device_topic("eye", "image"), device_topic("eye", "still"), device_topic("hand", "still")
MYO_EMG, MYO_IMU = device_topic("myo", "emg"), device_topic("myo", "imu")


@dataclass(frozen=True)
class StillRecord:
    key: CaptureKey
    view: str  # "eye" or "hand"
    data: bytes  # the image file bytes exactly as stored (JPEG)
    format: str
    log_time_ns: int
    path: Path

    @property
    def image_id(self) -> str:
        return self.key.image_id(self.view)


class TrialFileError(ValueError):
    """A file that is not a readable graspkit trial; the message names the file."""


def trial_key(path: str | Path) -> CaptureKey:
    """The capture a trial file belongs to, from its ``trial`` metadata record."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            for m in reader.iter_metadata():
                if m.name == TRIAL_RECORD:
                    md = m.metadata
                    return CaptureKey(md["session_id"], md["object_id"], md["orientation"], int(md.get("trial", 0)))
    except TrialFileError:
        raise
    except Exception as exc:
        raise TrialFileError(
            f"{path}: cannot read MCAP metadata ({exc}); if the recorder crashed, run `graspkit recover {path}`"
        ) from exc
    raise TrialFileError(f"{path}: no 'trial' metadata record; not a graspkit trial file")


def iter_trial_files(root: str | Path) -> Iterator[Path]:
    """Trial files under a root (a session folder, a folder of sessions, or one file)."""
    root = Path(root)
    if root.is_file():
        yield root
        return
    if not root.exists():
        raise FileNotFoundError(f"{root} does not exist; pass the --out folder given to `graspkit record`")
    yield from sorted(p for p in root.rglob("*.mcap") if not p.name.endswith(".recovering.mcap"))


def read_stills(path: str | Path, views=("eye", "hand")) -> list[StillRecord]:
    """Every still of the wanted views in one trial file (normally one per view)."""
    path = Path(path)
    key = trial_key(path)
    topics = [t for v, t in (("eye", EYE_STILL), ("hand", HAND_STILL)) if v in views]
    out: list[StillRecord] = []
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _schema, channel, message, proto in reader.iter_decoded_messages(topics=topics):
                view = "eye" if channel.topic == EYE_STILL else "hand"
                out.append(
                    StillRecord(key, view, bytes(proto.data), proto.format or "jpeg", message.log_time, path)
                )
    except Exception as exc:
        raise TrialFileError(f"{path}: cannot read stills ({exc})") from exc
    return out


def iter_stills(root: str | Path, views=("eye", "hand")) -> Iterator[StillRecord | TrialFileError]:
    """Stills of every trial under ``root``; unreadable files are yielded as errors, not raised,
    so one bad file never stops an import."""
    for p in iter_trial_files(root):
        try:
            yield from read_stills(p, views)
        except TrialFileError as exc:
            yield exc
