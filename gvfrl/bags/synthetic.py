"""A tiny synthetic drive written as a real bag, with known truth (tests, benchmark, examples).

The robot drives counter-clockwise on a circle of radius ``radius`` (m) about the origin at
``speed`` (m/s) with a sinusoidal lateral offset; poses are published at irregular times
(optionally with gaps), the camera at 10 Hz (optionally dropping frames), commands at 10 Hz.
Known truth at any time: position, yaw, alpha, beta, speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .config import BagTopicsConfig, ImageConfig
from .writer import BagWriter

__all__ = ["CircleDrive", "circle_waypoints", "synthetic_frame", "write_synthetic_bag"]


def circle_waypoints(radius: float = 1.5, n: int = 200) -> np.ndarray:
    """(n, 2) counter-clockwise circle waypoints (m) about the origin."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([radius * np.cos(th), radius * np.sin(th)], 1)


@dataclass
class CircleDrive:
    """Ground truth of the synthetic drive (times in s since the bag start)."""

    radius: float = 1.5
    speed: float = 0.4
    offset_amp: float = 0.08
    offset_freq: float = 0.3
    half_width: float = 0.38

    def offset(self, t):
        """Signed lateral offset (m, + left = towards the centre for CCW)."""
        return self.offset_amp * np.sin(2 * np.pi * self.offset_freq * np.asarray(t, float))

    def pose(self, t):
        """(x, y, yaw) at times t: on the circle of radius ``radius - offset``, heading along
        the path (so yaw differs from the road's tangent by the path's slope)."""
        t = np.asarray(t, float)
        th = self.speed * t / self.radius
        r = self.radius - self.offset(t)
        x, y = r * np.cos(th), r * np.sin(th)
        # velocity by differentiation of the path (exact)
        dth = self.speed / self.radius
        dr = -self.offset_amp * 2 * np.pi * self.offset_freq * np.cos(2 * np.pi * self.offset_freq * t)
        vx = dr * np.cos(th) - r * np.sin(th) * dth
        vy = dr * np.sin(th) + r * np.cos(th) * dth
        return x, y, np.arctan2(vy, vx)

    def truth(self, t):
        """alpha, beta (eq. 13) and speed (m/s) at times t."""
        t = np.asarray(t, float)
        x, y, yaw = self.pose(t)
        th = np.arctan2(y, x)
        heading = th + np.pi / 2
        alpha = np.clip(self.offset(t) / self.half_width, -1, 1)
        beta = np.clip((heading - yaw + np.pi) % (2 * np.pi) - np.pi, -np.pi / 2, np.pi / 2)
        eps = 1e-4
        xa, ya, _ = self.pose(t + eps)
        xb, yb, _ = self.pose(t - eps)
        return alpha, beta, np.hypot(xa - xb, ya - yb) / (2 * eps)


def synthetic_frame(k: int, cfg: ImageConfig) -> np.ndarray:
    """A deterministic (height, width, 3) BGR frame with smooth structure (frame number k)."""
    rng = np.random.default_rng(k)
    small = rng.integers(20, 235, size=(9, 16, 3)).astype(np.uint8)
    img = cv2.resize(small, (cfg.width, cfg.height), interpolation=cv2.INTER_CUBIC)
    x0 = int((k * 7) % cfg.width)
    cv2.line(img, (x0, cfg.height - 1), (cfg.width // 2, cfg.height // 3), (250, 250, 250), max(cfg.width // 80, 2))
    return img


@dataclass
class SyntheticBag:
    """What :func:`write_synthetic_bag` wrote: the path, the frame stamps and truth."""

    path: Path
    camera_t: np.ndarray
    pose_t: np.ndarray
    action_t: np.ndarray
    frames: dict = field(default_factory=dict)


def write_synthetic_bag(path, fmt: str = "ros1", seconds: float = 3.0, topics: BagTopicsConfig | None = None,
                        image: ImageConfig | None = None, drive: CircleDrive | None = None, seed: int = 0,
                        pose_rate_hz: float = 7.0, pose_gaps=(), drop_frames=(), raw_images: bool = False,
                        jpeg_quality: int = 95, t0_ns: int = 1_700_000_000_000_000_000, keep_frames: bool = False,
                        imu: bool = True, chunk_bytes: int | None = None) -> SyntheticBag:
    """Write the synthetic drive to a bag (header stamps = true capture times).

    Args:
        pose_gaps: (start, stop) intervals (s) without localization messages.
        drop_frames: camera frame numbers not written.
        raw_images: write ``sensor_msgs/Image`` bgr8 instead of JPEG CompressedImage
            (``topics.camera.msgtype`` must match).
        keep_frames: keep the BGR frames written (by frame number) in the result.
        chunk_bytes: ROS1 chunk size (see :class:`~gvfrl.bags.writer.BagWriter`).
    """
    topics = topics or BagTopicsConfig()
    image = image or ImageConfig()
    drive = drive or CircleDrive()
    rng = np.random.default_rng(seed)
    dt = 0.1
    cam_t = np.arange(0.0, seconds + 1e-9, dt)
    ivals = rng.uniform(0.5, 1.5, size=int(seconds * pose_rate_hz * 2) + 10) / pose_rate_hz
    pose_t = np.concatenate([[0.0], np.cumsum(ivals)])
    pose_t = pose_t[pose_t <= seconds + 1e-9]
    pose_t = np.append(pose_t, seconds) if pose_t[-1] < seconds else pose_t
    for a, b in pose_gaps:
        pose_t = pose_t[(pose_t <= a) | (pose_t >= b)]
    act_t = cam_t.copy()
    events = []
    for k, t in enumerate(cam_t):
        if k not in set(drop_frames):
            events.append((t + 0.004, t, "camera", k))
    for t in pose_t:
        events.append((t + 0.02, t, "pose", None))
    for k, t in enumerate(act_t):
        events.append((t, t, "action", k))
        if imu:
            events.append((t + 0.001, t, "imu", k))
    events.sort(key=lambda e: e[0])
    frames = {}
    ns = lambda s: t0_ns + int(round(s * 1e9))  # noqa: E731
    with BagWriter(path, fmt, topics, chunk_bytes=chunk_bytes) as w:
        for t_bag, t, kind, k in events:
            if kind == "camera":
                img = synthetic_frame(k, image)
                if keep_frames:
                    frames[k] = img
                if raw_images:
                    w.write_raw_image(ns(t_bag), ns(t), img)
                else:
                    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
                    w.write_jpeg(ns(t_bag), ns(t), buf.tobytes())
            elif kind == "pose":
                x, y, yaw = drive.pose(t)
                w.write_pose(ns(t_bag), ns(t), float(x), float(y), float(yaw))
            elif kind == "action":
                w.write_action(ns(t_bag), ns(t), steer=0.1 * np.sin(k / 5.0), speed=0.3 + 0.01 * (k % 7))
            elif kind == "imu" and w.has("imu"):
                w.write_imu(ns(t_bag), ns(t), yaw_rate=0.2, accel_x=0.0)
    return SyntheticBag(Path(path), cam_t, pose_t, act_t, frames)


def small_image_config() -> ImageConfig:
    """A small camera (384x216, crop 192x108, top 12, x2 -> 96x48) for fast tests."""
    return ImageConfig(width=384, height=216, crop_w=192, crop_h=108, top=12, factor=2)


def synthetic_process_config(inputs, out, waypoints, **kw):
    """A :class:`~gvfrl.bags.config.ProcessConfig` for synthetic bags (small images, one
    road ``waypoints`` for every bag, one worker, no progress bar); ``kw`` overrides fields."""
    from .config import ProcessConfig, RoadSpec

    base = dict(image=small_image_config(), inputs=[str(p) for p in inputs], out=str(out),
                roads=[RoadSpec(pattern="*", waypoints=str(waypoints))], workers=1, progress=False)
    base.update(kw)
    return ProcessConfig(**base)
