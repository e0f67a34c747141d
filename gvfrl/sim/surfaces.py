"""Floor and road surfaces: how they look (texture) and how they drive (slip, grip).

A world definition file names its surface; adding a surface means adding an entry here.
Colours are BGR 0-255. ``yaw_slip`` is the fraction of the commanded yaw rate a differential
drive loses on that floor when it creeps (skid steering on high-friction carpet), and
``yaw_slip_per_speed`` what it loses more per m/s of speed (the slip grows with speed: the
appendix blames "inaccuracies in the MPC forward model resulting from the friction between
the wheels and the carpet in the test runs, especially at higher speeds"); ``grip`` scales the lateral
acceleration a car can hold before it understeers (1 = dry asphalt). ``shake`` scales the
camera shake while turning (rad of pitch/roll per rad/s of yaw rate).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Surface", "SURFACES", "get_surface"]


@dataclass(frozen=True)
class Surface:
    name: str
    color: tuple[int, int, int]
    noise: float  # texture contrast, gray levels (std of the coarse pattern)
    grain: float  # size of the coarse pattern (m)
    fine_noise: float  # std of the per-texel speckle (gray levels)
    yaw_slip: float = 0.0
    yaw_slip_per_speed: float = 0.0  # per m/s
    grip: float = 1.0
    shake: float = 0.0


SURFACES: dict[str, Surface] = {
    # Jackal floors: two carpets; the training data is mostly on carpet_a (about 80%), the
    # test roads lie on carpet_b, which is rarer in training, looks different and grips more.
    "carpet_a": Surface("carpet_a", (92, 84, 78), noise=9.0, grain=0.04, fine_noise=5.0,
                        yaw_slip=0.10, yaw_slip_per_speed=0.15, shake=0.010),
    "carpet_b": Surface("carpet_b", (70, 88, 112), noise=13.0, grain=0.025, fine_noise=7.0,
                        yaw_slip=0.22, yaw_slip_per_speed=0.30, shake=0.020),
    # TORCS-like road surfaces (gray worlds: only luminance matters there)
    "asphalt": Surface("asphalt", (96, 96, 96), noise=5.0, grain=2.0, fine_noise=3.0, grip=1.0),
    "asphalt_dark": Surface("asphalt_dark", (58, 58, 58), noise=4.0, grain=3.0, fine_noise=2.0,
                            grip=1.05),
    "concrete": Surface("concrete", (150, 150, 150), noise=6.0, grain=1.5, fine_noise=3.0,
                        grip=0.95),
    "dirt": Surface("dirt", (70, 105, 135), noise=12.0, grain=1.0, fine_noise=6.0, grip=0.6),
    "grass": Surface("grass", (60, 120, 70), noise=10.0, grain=3.0, fine_noise=5.0, grip=0.4),
    "sand": Surface("sand", (120, 170, 190), noise=9.0, grain=2.0, fine_noise=4.0, grip=0.4),
    "snow": Surface("snow", (225, 225, 230), noise=6.0, grain=4.0, fine_noise=3.0, grip=0.4),
    "gravel": Surface("gravel", (110, 115, 120), noise=14.0, grain=0.5, fine_noise=8.0,
                      grip=0.5),
}


def get_surface(name: str, where: str = "") -> Surface:
    """The surface called ``name``; a clear error naming ``where`` it was asked for."""
    try:
        return SURFACES[name]
    except KeyError:
        raise ValueError(
            f"{where}: unknown surface {name!r}; known: {sorted(SURFACES)}"
        ) from None
