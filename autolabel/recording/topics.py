"""Topics of a recording: what each is good for, and which one to use for each purpose."""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

from autolabel.errors import BagError
from autolabel.recording.containers import Recording
from autolabel.recording.gnss import FIX_TYPE, HEADING_KINDS_BY_TYPE

__all__ = [
    "CAMERA_INFO_TYPE",
    "IMAGE_TYPES",
    "KIND_OPTIONS",
    "TopicInfo",
    "select_topic",
    "topic_kind",
]

IMAGE_TYPES = frozenset({"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"})
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
KIND_OPTIONS = {
    "image": "--image-topic",
    "camera_info": "[camera].info_topic",
    "fix": "--fix-topic",
    "heading": "--heading-topic",
}


def topic_kind(msgtype: str) -> str | None:
    """Return 'image', 'camera_info', 'fix', 'heading' or None for a message type."""
    if msgtype in IMAGE_TYPES:
        return "image"
    if msgtype == CAMERA_INFO_TYPE:
        return "camera_info"
    if msgtype == FIX_TYPE:
        return "fix"
    if msgtype in HEADING_KINDS_BY_TYPE:
        return "heading"
    return None


class TopicInfo(NamedTuple):
    """One topic of a recording."""

    name: str
    msgtype: str
    """Normalised type name, e.g. 'sensor_msgs/msg/NavSatFix'."""
    msgcount: int
    """Messages on the topic."""

    @property
    def kind(self) -> str | None:
        """What autolabel uses the topic for, or None."""
        return topic_kind(self.msgtype)


def _listing(topics: Iterable[TopicInfo]) -> str:
    return ", ".join(f"{t.name} ({t.msgtype}, {t.msgcount})" for t in topics)


def select_topic(
    recording: Recording,
    topics: dict[str, TopicInfo],
    kind: str,
    requested: str | None,
) -> str | None:
    """Return the topic of `kind` to use: `requested`, else the only candidate, else None.

    Raises:
        BagError: when `requested` is missing, of the wrong type or empty, or when several
            candidates exist and none was requested (the message lists them).
    """
    option = KIND_OPTIONS[kind]
    candidates = [t for t in topics.values() if t.kind == kind]
    if requested is not None:
        if requested not in topics:
            raise BagError(
                f"{recording}: no topic {requested!r} ({option}); "
                f"{kind} topics: {_listing(candidates) or 'none'}"
            )
        info = topics[requested]
        if info.kind != kind:
            raise BagError(
                f"{recording}: topic {requested} is {info.msgtype}, not a {kind} topic; "
                f"{kind} topics: {_listing(candidates) or 'none'}"
            )
        if info.msgcount == 0:
            others = [t for t in candidates if t.msgcount and t.name != requested]
            raise BagError(
                f"{recording}: topic {requested} has no messages; choose another with {option}"
                f" ({_listing(others) or 'no other candidates'})"
            )
        return requested
    usable = [t for t in candidates if t.msgcount > 0]
    if len(usable) == 1:
        return usable[0].name
    if not usable:
        return None
    raise BagError(
        f"{recording}: {len(usable)} {kind} topics, choose one with {option}: {_listing(usable)}"
    )


def spelled(msgtype: str, container: str) -> str:
    """Return a message type as its recording's ROS spells it.

    `sensor_msgs/NavSatFix` in a ROS 1 bag (or ROS 1 MCAP), `sensor_msgs/msg/NavSatFix` in ROS 2.
    """
    return msgtype.replace("/msg/", "/") if container.startswith("ros1") else msgtype
