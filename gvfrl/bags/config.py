"""Structured (dataclass) configs of the bag pipeline, registered in Hydra's ConfigStore.

Two apps use them: ``python -m gvfrl.process`` (:class:`ProcessConfig`) and
``python -m gvfrl.collect`` (:class:`CollectConfig`). Both share the topic/type/field mapping
:class:`BagTopicsConfig` (config group ``bags``, default ``conf/bags/jackal.yaml``), so a bag
recorded with other topic names or message types is processed by editing YAML only.

Because every config is a dataclass, Hydra/OmegaConf reject a wrong key or a value of the
wrong type at start-up with an error naming the field; :func:`validate_process` and
:func:`validate_collect` add the range checks a type cannot express.

Where the paper is silent the defaults below are choices (documented in ``docs/bags.md``).
"""

from __future__ import annotations

import math

from dataclasses import dataclass, field
from typing import Dict, List, Optional

from ..config import CameraSchema

__all__ = [
    "FieldMap",
    "StreamConfig",
    "BagTopicsConfig",
    "GridConfig",
    "ImageConfig",
    "ChecksConfig",
    "RoadSpec",
    "ProcessConfig",
    "LocalizationNoiseConfig",
    "CollectConfig",
    "ExpertConfig",
    "ControllerConfig",
    "register_configs",
    "validate_process",
    "validate_collect",
]


@dataclass
class FieldMap:
    """Where one value lives in a message: a dotted attribute ``path`` and an affine map.

    The value used is ``scale * msg.<path> + offset``. For a quaternion path (the pose's
    ``orientation``) the yaw (rad) is extracted first and ``scale``/``offset`` apply to it.
    """

    path: str = ""
    scale: float = 1.0
    offset: float = 0.0


@dataclass
class StreamConfig:
    """One recorded stream: its topic, its message type and how to read its fields.

    Args:
        topic: topic name in the bag.
        msgtype: message type, ROS1 (``sensor_msgs/Imu``) or ROS2 (``sensor_msgs/msg/Imu``)
            spelling; the bag's connection must have this type.
        fields: logical name -> :class:`FieldMap` (see each stream's expected names in
            ``docs/bags.md``).
        stamp: ``header`` (the message's ``header.stamp``, the capture time) or ``bag``
            (the time the recorder received it). Types without a header need ``bag``.
        required: a missing topic is an error (``True``) or the stream is simply absent.
    """

    topic: str = ""
    msgtype: str = ""
    fields: Dict[str, FieldMap] = field(default_factory=dict)
    stamp: str = "header"
    required: bool = True


def _camera() -> StreamConfig:
    return StreamConfig(topic="/camera/image_color/compressed", msgtype="sensor_msgs/msg/CompressedImage")


def _pose() -> StreamConfig:
    return StreamConfig(
        topic="/amcl_pose",
        msgtype="geometry_msgs/msg/PoseWithCovarianceStamped",
        fields={
            "x": FieldMap("pose.pose.position.x"),
            "y": FieldMap("pose.pose.position.y"),
            "yaw": FieldMap("pose.pose.orientation"),
        },
    )


def _imu() -> StreamConfig:
    return StreamConfig(
        topic="/imu/data",
        msgtype="sensor_msgs/msg/Imu",
        fields={"yaw_rate": FieldMap("angular_velocity.z"), "accel_x": FieldMap("linear_acceleration.x")},
        required=False,
    )


def _action() -> StreamConfig:
    return StreamConfig(
        topic="/cmd_drive",
        msgtype="ackermann_msgs/msg/AckermannDriveStamped",
        fields={"steer": FieldMap("drive.steering_angle"), "speed": FieldMap("drive.speed")},
    )


@dataclass
class BagTopicsConfig:
    """Topic/type/field mapping of a robot's bags (config group ``bags``).

    ``camera`` must be ``sensor_msgs/CompressedImage`` (JPEG/PNG) or ``sensor_msgs/Image``
    (``mono8``/``bgr8``/``rgb8``/``bgra8``/``rgba8``); ``pose`` needs fields ``x``, ``y``, ``yaw``;
    ``action`` needs ``steer`` (rad) and ``speed`` (m/s); ``imu`` is optional and only counted.
    ``msg_defs``: extra message types, type name -> ``.msg`` text (or a path to a .msg file),
    registered with ``rosbags.typesys.get_types_from_msg`` for reading bags without embedded
    definitions and for writing (``ackermann_msgs`` is built in here).
    """

    camera: StreamConfig = field(default_factory=_camera)
    pose: StreamConfig = field(default_factory=_pose)
    imu: StreamConfig = field(default_factory=_imu)
    action: StreamConfig = field(default_factory=_action)
    msg_defs: Dict[str, str] = field(default_factory=dict)


@dataclass
class GridConfig:
    """Resampling of all streams onto a fixed grid.

    Args:
        rate_hz: grid rate (Hz), paper: 10.
        max_pose_gap_s: localization gaps up to this long (s) are bridged by linear
            interpolation; a longer gap splits the data into segments [choice: 1.0 s].
        camera_tolerance_s: a grid time takes the camera frame nearest to it if within this
            tolerance (s); otherwise the step is a *dropped frame*: the row is left out and the
            segment splits there [choice: 0.05 s = half a period at 10 Hz].
        min_segment_steps: shorter segments are discarded (counted in the summary).
        max_action_age_s: the zero-order-held action may be at most this old (s); an older
            one means the controller was silent: the step is left out and the segment splits.
    """

    rate_hz: float = 10.0
    max_pose_gap_s: float = 1.0
    camera_tolerance_s: float = 0.05
    min_segment_steps: int = 2
    max_action_age_s: float = 1.0


@dataclass
class ImageConfig:
    """Camera preprocessing (appendix: 1920x1080 -> centre 960x540 -> top 60 off -> /8 -> gray).

    Args:
        width, height: expected sensor size (px); a frame of another size is an error.
        crop_w, crop_h: centre crop (px); top: rows dropped from the crop's top (px);
        factor: downsampling factor (output = (crop_h - top) / factor x crop_w / factor).
        reduce: libjpeg decode scale (1, 2, 4, 8) for the fast path, 0 = the largest that keeps
            the crop exact on the reduced grid.
        fast: use the fast path (reduced decode + INTER_AREA); False = reference path.
    """

    width: int = 1920
    height: int = 1080
    crop_w: int = 960
    crop_h: int = 540
    top: int = 60
    factor: int = 8
    reduce: int = 0
    fast: bool = True

    @property
    def out_hw(self) -> tuple[int, int]:
        """(rows, cols) of the policy image."""
        return (self.crop_h - self.top) // self.factor, self.crop_w // self.factor


@dataclass
class ChecksConfig:
    """Limits of the value checks (docs/bags.md, "Integrity"); a value beyond them is an error,
    or with ``skip_bad_frames`` a sample left out and counted.

    Args:
        max_pose_speed: two consecutive poses may be at most ``max_pose_speed * max(dt, 1 /
            grid.rate_hz)`` apart (m/s) [choice: 5 m/s, 2.5x the Jackal's top speed; the
            ``1 / rate`` floor keeps localization jitter between close stamps from counting].
        max_pose_yaw_rate: the same for the yaw change (rad/s) [choice: 10 rad/s].
        max_abs_action: largest |steer| (rad, or rad/s for Twist commands) and |speed| (m/s).
        max_abs_imu: largest |value| of an IMU field (rad/s, m/s^2).
    """

    max_pose_speed: float = 5.0
    max_pose_yaw_rate: float = 10.0
    max_abs_action: float = 10.0
    max_abs_imu: float = 1000.0


@dataclass
class RoadSpec:
    """Which road a bag was driven on.

    Args:
        pattern: glob matched against the bag's file/folder name (``fnmatch``).
        waypoints: CSV (``x,y`` per line) or YAML (list of [x, y] or ``{points: ...}``) file of
            the centre waypoints; relative paths are relative to the roads file's folder.
        name: road name (default: the waypoint file's stem).
        crossing: the road crosses itself: use the sliding-window search (eq. 14).
        window: eq. 14's w (waypoints), paper: 10.
        half_width: H (m), paper: 0.38.
        direction: ``auto`` (the driving direction is the one the robot's heading agrees with),
            ``forward`` (waypoint order) or ``reverse``.
    """

    pattern: str = "*"
    waypoints: str = ""
    name: Optional[str] = None
    crossing: bool = False
    window: int = 10
    half_width: float = 0.38
    direction: str = "auto"


@dataclass
class ProcessConfig:
    """``python -m gvfrl.process``: bags -> processed dataset (see docs/conventions.md).

    Args:
        inputs: bag files, ROS2 bag folders, folders holding bags, or globs.
        out: dataset folder to write.
        overwrite: replace an existing dataset at ``out``.
        roads: road assignment (first matching pattern wins); ``roads_file``: a YAML file with a
            ``roads:`` list of the same (the collector writes ``<bags>/roads.yaml``); with
            neither, the ``roads.yaml`` of the input folders is used.
        workers: worker processes (one bag each), 0 = min(2, number of bags).
        skip_bad_bags: skip (and report) bags that fail instead of stopping.
        skip_bad_frames: leave out (and count per bag) a corrupt camera frame's rows like a
            dropped frame, and a non-finite or out-of-limit pose, action or IMU sample, instead
            of failing the bag (default: fail; a silently damaged training set is worse than a
            stopped run).
        checks: the value checks' limits (:class:`ChecksConfig`).
        beta_ahead_m: with a distance > 0 (m), also write the label ``beta_ahead``: the road
            angle that far ahead of the robot's projection on the centreline (rad,
            :func:`gvfrl.bags.labels.beta_ahead`; not in the appendix, docs/bags.md). 0 = the
            appendix's labels only.
        relabel: add the extra labels (``beta_ahead_m``) to the existing dataset ``out``
            instead of writing a new one: its bags' poses are read again (no image is
            decoded), checked to give its stored rows exactly, and the new column is added.
        progress: show a tqdm progress bar.
    """

    bags: BagTopicsConfig = field(default_factory=BagTopicsConfig)
    grid: GridConfig = field(default_factory=GridConfig)
    image: ImageConfig = field(default_factory=ImageConfig)
    inputs: List[str] = field(default_factory=lambda: ["data/bags"])
    out: str = "data/dataset"
    overwrite: bool = False
    roads: List[RoadSpec] = field(default_factory=list)
    roads_file: Optional[str] = None
    workers: int = 0
    skip_bad_bags: bool = False
    skip_bad_frames: bool = False
    checks: ChecksConfig = field(default_factory=ChecksConfig)
    beta_ahead_m: float = 0.0
    relabel: bool = False
    progress: bool = True


@dataclass
class LocalizationNoiseConfig:
    """AMCL-like localization on a LIDAR map: irregular rate, repeatable ~5 cm error.

    The error is *repeatable*: a smooth random field over the map (the map's distortion),
    the same at the same place in every bag and in the expert's waypoint recording, plus a
    small white jitter per message (a choice modelling the appendix's "repeatable to within
    roughly 5 centimeters").

    Args:
        rate_hz: mean publication rate (Hz, < 10); intervals are uniform in
            [(1 - rate_jitter), (1 + rate_jitter)] / rate_hz.
        bias_std: std (m) of the position error field, per axis.
        bias_scale_m: its spatial wavelength scale (m).
        jitter_std: white position noise (m) per message.
        yaw_bias_std, yaw_jitter_std: the same for yaw (rad).
        latency_s: mean delay between a message's header stamp and its bag time (s).
    """

    rate_hz: float = 7.0
    rate_jitter: float = 0.5
    bias_std: float = 0.035
    bias_scale_m: float = 3.0
    jitter_std: float = 0.005
    yaw_bias_std: float = 0.02
    yaw_jitter_std: float = 0.005
    latency_s: float = 0.03


@dataclass
class ExpertConfig:
    """The expert's centre waypoints: driven near the centre, localized, cleaned.

    Args:
        offset_std: std (m) of the expert's slowly varying lateral offset from the true centre.
        spacing_min, spacing_max: interval (m) between recorded waypoints (uniform).
        overlap: extra fraction of a lap recorded past the start (removed by cleaning).
        noise_std: localization jitter (m) on each waypoint.
        min_spacing: cleaning keeps waypoints at least this far apart (m); appendix: 2.5 cm.
    """

    offset_std: float = 0.015
    spacing_min: float = 0.02
    spacing_max: float = 0.08
    overlap: float = 0.1
    noise_std: float = 0.001
    min_spacing: float = 0.025


@dataclass
class ControllerConfig:
    """The random-walk controller's parameters (:class:`gvfrl.sim.controllers.RandomWalkController`).

    The appendix's targets advance within ``reach`` = 2.5 cm; with targets 8 cm apart the
    simulated Jackal often orbits a target it cannot reach (|beta| > 1.2 rad in 20-35 % of
    the steps in our checks), so the collector defaults to targets 25 cm apart and a 5 cm
    reach (a choice; about 2 % such steps).

    ``skip_angle`` (rad), ``skip_distance`` (m): a target within skip_distance that lies
    skip_angle or more off the heading is skipped (pi/2: only targets behind).
    """

    target_spacing: float = 0.25
    reach: float = 0.05
    pos_step: float = 0.02
    pos_clip: float = 0.3
    speed_step: float = 0.02
    skip_angle: float = 1.5707963267948966
    skip_distance: float = 0.3


@dataclass
class CollectConfig:
    """``python -m gvfrl.collect``: drive the simulated Jackal and write bags.

    Args:
        out: folder for bags, ``roads.yaml``, ``waypoints/`` and truth files.
        world: simulator world; roads: roads to drive (empty = the world's training roads).
        directions: driving directions (``ccw``, ``cw``).
        seconds_per_bag: bag length (s) on the training carpet; each (road, direction) also
            gets a bag on the test carpet of ``test_carpet_fraction`` of the total time.
        format: ``ros1`` (.bag), ``ros2_sqlite3`` or ``ros2_mcap``.
        camera_rate_hz: camera rate (Hz, a divisor of the 10 Hz control rate).
        imu_rate_hz: IMU rate (Hz, a multiple of nothing: sampled from the 10 Hz states).
        jpeg_quality: cv2 JPEG quality (0-100).
        max_speed: env's max speed (m/s).
        random_start: start each bag at a random place/offset/heading on the road (env's
            ``random_start``); False starts at the road's first point, centred.
        truth: also write ``<bag>.truth.npz`` (the simulator's true alpha, beta, speed per step).
        seed: master seed.
        camera: the simulated camera's lens and mount (:data:`gvfrl.config.CameraSchema`);
            recorded in ``collect_summary.json``; evaluate with the same ``env.camera``.
        workers: bags collected at once in worker processes (0 = min(2, CPUs, bags)); each
            bag depends only on its own seed, so the files are those of ``workers=1``.
    """

    bags: BagTopicsConfig = field(default_factory=BagTopicsConfig)
    camera: CameraSchema = field(default_factory=CameraSchema)
    localization: LocalizationNoiseConfig = field(default_factory=LocalizationNoiseConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    out: str = "data/bags"
    overwrite: bool = False
    world: str = "jackal"
    roads: List[str] = field(default_factory=list)
    directions: List[str] = field(default_factory=lambda: ["ccw", "cw"])
    test_carpet_fraction: float = 0.2
    seconds_per_bag: float = 20.0
    format: str = "ros1"
    camera_rate_hz: float = 10.0
    camera_drop_prob: float = 0.0
    imu_rate_hz: float = 10.0
    jpeg_quality: int = 90
    max_speed: float = 0.6
    random_start: bool = True
    truth: bool = True
    seed: int = 0
    progress: bool = True
    workers: int = 0


def _err(field_name: str, value, why: str) -> ValueError:
    return ValueError(f"config field {field_name}={value!r}: {why}")


def _validate_topics(b: BagTopicsConfig, prefix: str = "bags") -> None:
    need = {"pose": ("x", "y", "yaw"), "action": ("steer", "speed")}
    for name in ("camera", "pose", "imu", "action"):
        s: StreamConfig = getattr(b, name)
        if s.stamp not in ("header", "bag"):
            raise _err(f"{prefix}.{name}.stamp", s.stamp, "must be 'header' or 'bag'")
        if s.required and not s.topic:
            raise _err(f"{prefix}.{name}.topic", s.topic, "a required stream needs a topic")
        for key in need.get(name, ()):
            if key not in s.fields or not s.fields[key].path:
                raise _err(f"{prefix}.{name}.fields.{key}", s.fields.get(key), "missing field mapping")


def validate_process(cfg: ProcessConfig) -> None:
    """Range checks of a :class:`ProcessConfig` (a ValueError names the field)."""
    _validate_topics(cfg.bags)
    g, im = cfg.grid, cfg.image
    if g.rate_hz <= 0:
        raise _err("grid.rate_hz", g.rate_hz, "must be > 0")
    if g.max_pose_gap_s <= 0:
        raise _err("grid.max_pose_gap_s", g.max_pose_gap_s, "must be > 0")
    if not 0 < g.camera_tolerance_s:
        raise _err("grid.camera_tolerance_s", g.camera_tolerance_s, "must be > 0")
    if g.min_segment_steps < 1:
        raise _err("grid.min_segment_steps", g.min_segment_steps, "must be >= 1")
    if im.reduce not in (0, 1, 2, 4, 8):
        raise _err("image.reduce", im.reduce, "must be 0 (auto), 1, 2, 4 or 8")
    if not (0 < im.crop_w <= im.width and 0 < im.crop_h <= im.height):
        raise _err("image.crop_w/crop_h", (im.crop_w, im.crop_h), f"must fit in {im.width}x{im.height}")
    if not 0 <= im.top < im.crop_h:
        raise _err("image.top", im.top, "must be in [0, crop_h)")
    if im.factor < 1 or im.crop_w % im.factor or (im.crop_h - im.top) % im.factor:
        raise _err("image.factor", im.factor, "must divide crop_w and crop_h - top")
    if cfg.workers < 0:
        raise _err("workers", cfg.workers, "must be >= 0")
    if not (math.isfinite(cfg.beta_ahead_m) and cfg.beta_ahead_m >= 0):
        raise _err("beta_ahead_m", cfg.beta_ahead_m, "must be a finite distance >= 0 m (0 = not written)")
    for name in ("max_pose_speed", "max_pose_yaw_rate", "max_abs_action", "max_abs_imu"):
        v = getattr(cfg.checks, name)
        if not v > 0:
            raise _err(f"checks.{name}", v, "must be > 0")
    for i, r in enumerate(cfg.roads):
        if r.direction not in ("auto", "forward", "reverse"):
            raise _err(f"roads[{i}].direction", r.direction, "must be auto, forward or reverse")
        if not r.waypoints:
            raise _err(f"roads[{i}].waypoints", r.waypoints, "a waypoint file is required")


def validate_collect(cfg: CollectConfig) -> None:
    """Range checks of a :class:`CollectConfig` (a ValueError names the field)."""
    from ..config import camera_model
    _validate_topics(cfg.bags)
    try:
        camera_model(cfg.camera)
    except ValueError as err:
        raise ValueError(f"config field {err}") from None
    if cfg.format not in ("ros1", "ros2_sqlite3", "ros2_mcap"):
        raise _err("format", cfg.format, "must be ros1, ros2_sqlite3 or ros2_mcap")
    for d in cfg.directions:
        if d not in ("ccw", "cw"):
            raise _err("directions", d, "each must be 'ccw' or 'cw'")
    if not 0.0 <= cfg.test_carpet_fraction < 1.0:
        raise _err("test_carpet_fraction", cfg.test_carpet_fraction, "must be in [0, 1)")
    if cfg.seconds_per_bag <= 0:
        raise _err("seconds_per_bag", cfg.seconds_per_bag, "must be > 0")
    if cfg.workers < 0:
        raise _err("workers", cfg.workers, "must be >= 0")
    ratio = 10.0 / cfg.camera_rate_hz if cfg.camera_rate_hz > 0 else 0.0
    if cfg.camera_rate_hz <= 0 or abs(ratio - round(ratio)) > 1e-9:
        raise _err("camera_rate_hz", cfg.camera_rate_hz, "must divide the 10 Hz control rate")
    if not 0 <= cfg.jpeg_quality <= 100:
        raise _err("jpeg_quality", cfg.jpeg_quality, "must be in [0, 100]")
    if not 0 < cfg.localization.rate_hz < 10.0 + 1e-9:
        raise _err("localization.rate_hz", cfg.localization.rate_hz, "must be in (0, 10]")
    if not 0 <= cfg.localization.rate_jitter < 1:
        raise _err("localization.rate_jitter", cfg.localization.rate_jitter, "must be in [0, 1)")
    if not 0 <= cfg.camera_drop_prob < 1:
        raise _err("camera_drop_prob", cfg.camera_drop_prob, "must be in [0, 1)")


def register_configs() -> None:
    """Register the schemas in Hydra's ConfigStore (``process_schema``, ``collect_schema``,
    and ``bags/jackal_schema`` for the topic group)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="process_schema", node=ProcessConfig)
    cs.store(name="collect_schema", node=CollectConfig)
    cs.store(group="bags", name="bags_schema", node=BagTopicsConfig)
