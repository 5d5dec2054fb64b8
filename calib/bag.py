"""ROS bags as calibration captures: images and joint states read with ``rosbags`` (pure Python).

Bags: ROS 1 (``FILE.bag``), ROS 2 (a folder with ``metadata.yaml`` and ``.db3`` or ``.mcap``
files) and a single ROS 2 ``.mcap`` file. Messages: ``sensor_msgs/Image`` (raw ``rgb8``, ``bgr8``,
``rgba8``, ``bgra8``, ``mono8``, ``mono16``, ``8UC1``, ``8UC3``, ``16UC1``; either byte order),
``sensor_msgs/CompressedImage`` (JPEG or PNG, decoded by OpenCV) and ``sensor_msgs/JointState``
(joints picked by name, in any order; other joints such as a gripper's are dropped).

Times: each message's ``header.stamp`` (when the sensor captured it) by default, or with
``stamp="receive"`` the bag's record time (when the recorder received it). Times are kept as
integer nanoseconds and written as decimal text (``ns_text``), so Unix times lose nothing.

``bag_to_session`` turns a bag into a calibration session folder (CONTRACT.md "Calibration
session"); ``read_bag_capture`` is the reading half, for a command (``calib rig --bag``) that wants
the capture in memory. Pure decoding (``decode_image``, ``joint_positions``) is separate from IO.
"""

from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Literal, Mapping

import numpy as np

from rigtools.errors import InputError

Stamp = Literal["header", "receive"]
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
# raw encoding -> (numpy dtype, channels, the OpenCV conversion to the BGR / gray order PNG writers take)
RAW_ENCODINGS: dict[str, tuple[str, int, str | None]] = {
    "rgb8": ("u1", 3, "COLOR_RGB2BGR"), "bgr8": ("u1", 3, None), "8UC3": ("u1", 3, None),
    "rgba8": ("u1", 4, "COLOR_RGBA2BGRA"), "bgra8": ("u1", 4, None),
    "mono8": ("u1", 1, None), "8UC1": ("u1", 1, None), "mono16": ("u2", 1, None), "16UC1": ("u2", 1, None),
}


def ns_text(t_ns: int) -> str:
    """Integer nanoseconds as exact decimal seconds with 9 decimals (``1712345678.250000000``)."""
    t_ns = int(t_ns)
    sign, t_ns = ("-", -t_ns) if t_ns < 0 else ("", t_ns)
    return f"{sign}{t_ns // 1_000_000_000}.{t_ns % 1_000_000_000:09d}"


@dataclass(frozen=True)
class BagTopic:
    """A topic of a bag: its message type (ROS 2 spelling, ``sensor_msgs/msg/Image``) and count."""

    name: str
    msgtype: str
    count: int


@contextlib.contextmanager
def open_bag(path: str | Path) -> Iterator[tuple[object, dict[str, BagTopic]]]:
    """Open a ROS 1 or ROS 2 bag; yields ``(reader, topics)`` (a ``rosbags`` AnyReader, topic -> BagTopic).

    Raises:
        InputError: the path is missing or is not a bag ``rosbags`` can read, naming it.
    """
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if not path.exists():
        raise InputError("bag not found (a ROS 1 .bag file, a ROS 2 bag folder, or a .mcap file)", source=path)
    if path.is_file() and path.suffix not in (".bag", ".mcap", ".db3"):
        raise InputError(f"not a bag: a ROS 1 bag ends in .bag, a ROS 2 bag is a folder with metadata.yaml "
                         f"(or one .mcap file), got '{path.suffix or path.name}'", source=path)
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        raise InputError(f"not a readable bag ({' '.join(str(exc).split()) or type(exc).__name__})",
                         source=path) from None
    try:
        topics: dict[str, BagTopic] = {}
        for c in reader.connections:
            old = topics.get(c.topic)
            topics[c.topic] = BagTopic(c.topic, c.msgtype, (old.count if old else 0) + c.msgcount)
        yield reader, topics
    finally:
        reader.close()


def _listing(topics: Mapping[str, BagTopic]) -> str:
    return ", ".join(f"{t.name} ({t.msgtype}, {t.count})" for t in sorted(topics.values(), key=lambda t: t.name)) \
        or "none"


def check_topic(topics: Mapping[str, BagTopic], topic: str, msgtypes: tuple[str, ...], *, source: str | Path) -> None:
    """Refuse a topic that is not in the bag (listing the bag's topics), of another type, or empty."""
    if topic not in topics:
        raise InputError(f"no topic '{topic}' in the bag (its topics: {_listing(topics)})", source=source)
    t = topics[topic]
    if t.msgtype not in msgtypes:
        raise InputError(f"topic '{topic}' carries {t.msgtype}, not {' or '.join(msgtypes)}", source=source)
    if t.count == 0:
        raise InputError(f"topic '{topic}' has no messages", source=source)


def message_time_ns(msg, receive_ns: int, *, stamp: Stamp) -> int:
    """A message's time in integer nanoseconds: ``header.stamp`` or the bag's receive time."""
    if stamp == "receive":
        return int(receive_ns)
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def decode_image(msg, msgtype: str) -> np.ndarray:
    """The pixels of a ``sensor_msgs/Image`` or ``CompressedImage`` message, ready for a PNG writer.

    Returns:
        (H, W) uint8 / uint16 for one channel, (H, W, 3) or (H, W, 4) uint8 in OpenCV's BGR(A) order.

    Raises:
        ValueError: an unsupported encoding or format, or data that does not decode (the message names it).
    """
    import cv2

    data = np.asarray(msg.data, dtype=np.uint8)
    if msgtype == "sensor_msgs/msg/CompressedImage":
        fmt = str(msg.format)
        if "compresseddepth" in fmt.lower():
            raise ValueError(f"format '{fmt}' (compressedDepth) is not supported (JPEG and PNG are)")
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"compressed image (format '{fmt}') does not decode as JPEG or PNG")
        return img
    enc = str(msg.encoding)
    spec = RAW_ENCODINGS.get(enc)
    if spec is None:
        raise ValueError(f"image encoding '{enc}' is not supported (supported: {', '.join(RAW_ENCODINGS)})")
    dtype, channels, conversion = spec
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dtype).itemsize
    if h <= 0 or w <= 0 or step < w * channels * itemsize or data.size < h * step:
        raise ValueError(f"image data ({data.size} bytes, step {step}) does not hold {w}x{h} {enc}")
    rows = data[: h * step].reshape(h, step)[:, : w * channels * itemsize]        # (H, W*C*itemsize) bytes
    order = ">" if int(msg.is_bigendian) else "<"
    img = np.ascontiguousarray(rows).view(np.dtype(dtype).newbyteorder(order) if itemsize > 1 else dtype)
    img = img.reshape(h, w, channels).astype(dtype)                               # (H, W, C) native order
    img = img[..., 0] if channels == 1 else img
    return cv2.cvtColor(img, getattr(cv2, conversion)) if conversion is not None else img


def joint_positions(msg, joint_names: list[str] | tuple[str, ...]) -> np.ndarray | None:
    """(n,) positions of ``joint_names`` from a ``JointState`` (names in any order), or None when
    the message lacks one of them."""
    index = {str(n): k for k, n in enumerate(msg.name)}
    position = np.asarray(msg.position, dtype=np.float64)
    if any(n not in index or index[n] >= len(position) for n in joint_names):
        return None
    return position[[index[n] for n in joint_names]]


@dataclass(frozen=True, eq=False)
class JointStates:
    """Joint positions from a JointState topic.

    Attributes:
        joint_names: (n,) the joints kept, in the order asked for.
        t_ns: (N,) integer nanoseconds, increasing (the stamp chosen), int64.
        q: (N, n) positions, float64 as recorded.
        skipped: messages dropped: ``{"duplicate time": k, "joints missing": k}``.
    """

    joint_names: tuple[str, ...]
    t_ns: np.ndarray
    q: np.ndarray
    skipped: dict[str, int] = field(default_factory=dict)


def _pick_joints(wanted: list[str], present: list[str], required: list[str], *, topic: str,
                 source: str | Path) -> list[str]:
    """The joints to keep: ``wanted`` that the messages carry; every ``required`` one must be there."""
    keep = [n for n in wanted if n in present]
    if not keep and (required or wanted):
        raise InputError(f"topic '{topic}' names no joint of the rig's robot (it has: {', '.join(present)}; the rig "
                         f"needs: {', '.join(required or wanted)})", source=source)
    missing = [n for n in required if n not in present]
    if missing:
        raise InputError(f"topic '{topic}' lacks joint {', '.join(missing)} (it has: {', '.join(present)})",
                         source=source)
    return keep


@dataclass(frozen=True, eq=False)
class BagCapture:
    """What a calibration needs from a bag.

    Attributes:
        images: camera -> [(t_ns, path of the written PNG)], sorted by time.
        joints: the joint states.
        topics: the bag's topics.
        stamp: which time was used.
    """

    images: dict[str, list[tuple[int, Path]]]
    joints: JointStates
    topics: dict[str, BagTopic]
    stamp: Stamp


def read_bag_capture(bag: str | Path, *, images: Mapping[str, str], joints_topic: str, joint_names: list[str],
                     required_joints: list[str], image_dir: str | Path,
                     sizes: Mapping[str, tuple[int, int]] | None = None, stamp: Stamp = "header",
                     progress: bool = False) -> BagCapture:
    """Read image and joint-state topics of a bag in one pass; images go to ``image_dir/<camera>/<t>.png``.

    Args:
        bag: a ROS 1 ``.bag``, a ROS 2 bag folder, or a ``.mcap`` file.
        images: topic -> camera name.
        joints_topic: the ``sensor_msgs/JointState`` topic.
        joint_names: the joints to keep when the messages carry them (e.g. the robot's arm joints).
        required_joints: the joints that must be there (those the session's FK needs).
        image_dir: folder the camera folders are written into (created).
        sizes: camera -> (width, height) expected; an image of another size is refused.
        stamp: ``header`` (message header stamp) or ``receive`` (bag record time).
        progress: a progress bar on stderr (when it is a terminal).

    Returns:
        The capture; file names are the stamp in seconds, 9 decimals (exact nanoseconds).

    Raises:
        InputError: one line naming the bag: a topic not in it (with its topics), a wrong message
            type, no matching joint names, an unsupported image encoding, an unset header stamp,
            two images of a camera with the same time, an image of the wrong size.
    """
    import cv2

    bag = Path(bag)
    image_dir = Path(image_dir)
    with open_bag(bag) as (reader, topics):
        for topic in images:
            check_topic(topics, topic, IMAGE_TYPES, source=bag)
        check_topic(topics, joints_topic, (JOINT_STATE_TYPE,), source=bag)
        wanted = set(images) | {joints_topic}
        conns = [c for c in reader.connections if c.topic in wanted]
        out_images: dict[str, list[tuple[int, Path]]] = {cam: [] for cam in images.values()}
        seen: dict[str, set[int]] = {cam: set() for cam in images.values()}
        for cam in out_images:
            (image_dir / cam).mkdir(parents=True, exist_ok=True)
        t_joint, q_joint = [], []
        keep: list[str] | None = None
        missing_joints = 0
        messages = reader.messages(connections=conns)
        if progress and sys.stderr.isatty():
            from tqdm import tqdm
            messages = tqdm(messages, total=sum(c.msgcount for c in conns), desc="reading bag", unit="msg",
                            leave=False)
        for conn, receive_ns, raw in messages:
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # rosbags' errors for a damaged message vary by format
                raise InputError(f"topic '{conn.topic}': a {conn.msgtype} message does not deserialize "
                                 f"({' '.join(str(exc).split()) or type(exc).__name__})", source=bag) from None
            t_ns = message_time_ns(msg, receive_ns, stamp=stamp)
            if stamp == "header" and t_ns == 0:
                raise InputError(f"topic '{conn.topic}': a message has no header stamp (0); use the bag's receive "
                                 "time instead (--stamp receive)", source=bag)
            if conn.topic == joints_topic:
                if keep is None:
                    keep = _pick_joints(joint_names, [str(n) for n in msg.name], required_joints,
                                        topic=joints_topic, source=bag)
                q = joint_positions(msg, keep)
                if q is None:
                    missing_joints += 1
                    continue
                t_joint.append(t_ns)
                q_joint.append(q)
                continue
            cam = images[conn.topic]
            try:
                img = decode_image(msg, conn.msgtype)
            except ValueError as exc:
                raise InputError(f"topic '{conn.topic}' at {ns_text(t_ns)} s: {exc}", source=bag) from None
            if sizes and cam in sizes and (img.shape[1], img.shape[0]) != tuple(sizes[cam]):
                w, h = sizes[cam]
                raise InputError(f"topic '{conn.topic}' at {ns_text(t_ns)} s: image is {img.shape[1]}x{img.shape[0]} "
                                 f"but camera '{cam}' is {w}x{h} in the rig", source=bag)
            if t_ns in seen[cam]:
                raise InputError(f"topic '{conn.topic}': two images with the same time {ns_text(t_ns)} s "
                                 f"({stamp} stamp)", source=bag)
            seen[cam].add(t_ns)
            path = image_dir / cam / f"{ns_text(t_ns)}.png"
            if not cv2.imwrite(str(path), img):
                raise InputError("could not write the image", source=path)
            out_images[cam].append((t_ns, path))
    if not t_joint:
        raise InputError(f"topic '{joints_topic}': no message carries the joints {', '.join(keep or [])}", source=bag)
    t = np.array(t_joint, dtype=np.int64)
    q = np.stack(q_joint)                                                          # (N, n)
    order = np.argsort(t, kind="stable")
    t, q = t[order], q[order]
    first = np.concatenate([[True], np.diff(t) > 0])
    skipped = {k: v for k, v in (("duplicate time", int((~first).sum())), ("joints missing", missing_joints)) if v}
    joints = JointStates(tuple(keep or ()), t[first], q[first], skipped)
    for cam in out_images:
        out_images[cam].sort()
    return BagCapture(out_images, joints, topics, stamp)


def joint_log_text(joints: JointStates) -> str:
    """``joints.csv`` text: ``t`` (exact decimal seconds) and one column per joint (``repr``: round-trips exactly)."""
    lines = [",".join(["t", *joints.joint_names])]
    for t_ns, row in zip(joints.t_ns, joints.q):
        lines.append(",".join([ns_text(int(t_ns)), *(repr(float(v)) for v in row)]))
    return "\n".join(lines) + "\n"


def _robot_joints(rig) -> list[str]:
    """Every movable joint of the rig's robot (base first), or none for a rig without kinematics."""
    if rig.urdf is None and rig.links is not None:
        return []
    robot = rig.robot()
    names: list[str] = []
    for link in robot.links:
        for n in robot.joint_names(link):
            if n not in names:
                names.append(n)
    return names


def bag_to_session(*, bag: str | Path, images: Mapping[str, str], joints_topic: str, rig: str | Path,
                   target: str | Path, board: str, out: str | Path, stamp: Stamp = "header",
                   intrinsics_optional: bool = False, progress: bool = False) -> tuple[Path, BagCapture]:
    """Write a calibration session folder (CONTRACT.md "Calibration session") from a ROS bag.

    ``OUT/<camera>/<t>.png`` for every image message (``t`` its stamp in seconds), ``OUT/joints.csv``
    (``t`` + the rig robot's joints the messages carry, e.g. ``panda_joint1..7``; a gripper's are
    dropped), ``OUT/session.yaml`` (``rig`` and ``target`` as paths relative to OUT, ``board``,
    ``cameras`` in the order of ``images``). Written into a hidden folder beside OUT and renamed
    into place once ``calib.session.load_session`` has read it back, so a refused bag leaves nothing.

    Args:
        bag: a ROS 1 ``.bag``, a ROS 2 bag folder, or a ``.mcap`` file.
        images: topic -> camera (a camera of ``rig``), one topic per camera.
        joints_topic: the ``sensor_msgs/JointState`` topic.
        rig, target: the rig and target files the session refers to (checked now).
        board: ``fixed`` or the robot link the board rides on.
        out: the session folder to create (must not exist, or be empty).
        stamp: ``header`` (default: the message header stamp) or ``receive`` (the bag's record time).
        intrinsics_optional: a camera of ``rig`` may come without ``K`` (``calib.session.session_rig``: a session
            for ``calib rig --intrinsics calibrate``); its images' size is then not checked against the rig's.
        progress: a progress bar on stderr (when it is a terminal).

    Returns:
        (the session folder, the capture read; its image paths are under OUT).

    Raises:
        InputError: one line naming the file: see ``read_bag_capture``; a camera not in the rig, a
            camera given twice, an existing non-empty OUT, OUT inside the bag.
    """
    import yaml

    from functools import partial

    from rigtools.io import check_new_folder, staged_folder

    from .session import SESSION_VERSION, load_session, session_joints, session_rig
    from .targets import load_target

    bag, rig_path, target_path, out = Path(bag), Path(rig), Path(target), Path(out)
    cameras = list(images.values())
    # a camera without K has no size before its images are read: a placeholder here, only for the
    # rig's cameras and joints; the staged session read back (load_session) checks its images
    rig_obj, without = session_rig(rig_path, cameras, board=board, intrinsics_optional=intrinsics_optional,
                                   image_size=lambda c: (1, 1))
    load_target(target_path)
    twice = [c for c in cameras if cameras.count(c) > 1]
    if twice:
        raise InputError(f"camera '{twice[0]}' is given for more than one topic", source=bag)
    for cam in cameras:
        rig_obj.camera(cam)
    required, _ = session_joints(rig_obj, cameras, board, source=rig_path)
    wanted = list(dict.fromkeys([*required, *_robot_joints(rig_obj)]))
    check_new_folder(out, bag, what="the bag it reads")
    sizes = {c: (rig_obj.cameras[c].camera.width, rig_obj.cameras[c].camera.height) for c in cameras
             if c not in without}
    with staged_folder(out) as tmp:
        capture = read_bag_capture(bag, images=images, joints_topic=joints_topic, joint_names=wanted,
                                   required_joints=required, image_dir=tmp, sizes=sizes, stamp=stamp,
                                   progress=progress)
        (tmp / "joints.csv").write_text(joint_log_text(capture.joints))
        # relative to OUT; the same from the staging folder, its sibling
        spec = {"version": SESSION_VERSION, "rig": os.path.relpath(rig_path.resolve(), out.resolve()),
                "target": os.path.relpath(target_path.resolve(), out.resolve()),
                "board": board, "cameras": cameras,
                "source": {"bag": str(bag.resolve()), "images": dict(images), "joints": joints_topic,
                           "stamp": stamp}}
        (tmp / "session.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
        _check_written(tmp, out, partial(load_session, intrinsics_optional=intrinsics_optional))
    moved = {cam: [(t, out / p.relative_to(tmp)) for t, p in ims] for cam, ims in capture.images.items()}
    return out, BagCapture(moved, capture.joints, capture.topics, capture.stamp)


def _check_written(tmp: Path, out: Path, load_session) -> None:
    """Read the staged session back; a refusal names OUT, not the staging folder."""
    try:
        load_session(tmp)
    except InputError as exc:
        raise InputError(str(exc).replace(str(tmp), str(out))) from None
