"""gvfrl.data.augment: random shift and photometric jitter of sampled GVF batches."""

import pytest
import torch
from tensordict import TensorDict

from gvfrl.data.augment import (PhotometricRanges, apply_luts, augment_batch, draw_shifts,
                                photometric_images, random_photometric, random_shift,
                                shift_images, shift_pad, split_augmentations)

H, W = 60, 120


def gen(seed=0):
    return torch.Generator().manual_seed(seed)


def batch(b=16, seed=0):
    g = gen(seed)
    px = torch.randint(0, 256, (b, 1, H, W), dtype=torch.uint8, generator=g)
    nx = torch.randint(0, 256, (b, 1, H, W), dtype=torch.uint8, generator=g)
    return TensorDict({"pixels": px, "speed": torch.rand(b, 1, generator=g),
                       "next": {"pixels": nx, "cumulant": torch.rand(b, 2, generator=g)}}, [b])


def test_shift_pad_is_drq_scaled_per_axis():
    assert shift_pad(84, 84) == (4, 4)
    assert shift_pad(60, 120) == (3, 6)  # 4 * 60 / 84 = 2.86, 4 * 120 / 84 = 5.71
    assert shift_pad(64, 128) == (3, 6)


def test_shift_moves_a_known_pattern_by_the_known_amount():
    """A single bright pixel at (20, 50) lands at (20 + dy, 50 + dx); the content moves
    down/right for positive shifts, and the uncovered border repeats the edge."""
    img = torch.zeros(3, 1, H, W, dtype=torch.uint8)
    img[:, 0, 20, 50] = 255
    dy, dx = torch.tensor([2, -3, 0]), torch.tensor([5, -6, 1])
    out = shift_images(img, dy, dx)
    for b in range(3):
        ys, xs = torch.nonzero(out[b, 0], as_tuple=True)
        assert ys.tolist() == [20 + int(dy[b])] and xs.tolist() == [50 + int(dx[b])]
    # a horizontal ramp shifted right by 4: out[x] = ramp[x - 4], the first 4 columns = ramp[0]
    ramp = torch.arange(W, dtype=torch.uint8).expand(1, 1, H, W).clone()
    right = shift_images(ramp, torch.tensor([0]), torch.tensor([4]))[0, 0, 0]
    assert right[:5].tolist() == [0] * 5 and right[10].item() == 6 and right[-1].item() == W - 5
    left = shift_images(ramp, torch.tensor([0]), torch.tensor([-4]))[0, 0, 0]
    assert left[0].item() == 4 and left[-5:].tolist() == [W - 1] * 5
    # a shift beyond the width leaves the replicated edge column everywhere
    far = shift_images(ramp.expand(2, 1, H, W), torch.tensor([0, 0]), torch.tensor([W + 5, -W - 5]))
    assert (far[0] == 0).all() and (far[1] == W - 1).all()
    # vertical: a row ramp shifted up by 2
    rows = torch.arange(H, dtype=torch.float32)[:, None].expand(1, 1, H, W).clone()
    up = shift_images(rows, torch.tensor([-2]), torch.tensor([0]))[0, 0, :, 7]
    assert up[0].item() == 2 and up[-3:].tolist() == [H - 1] * 3


def test_shift_equals_replicate_pad_then_crop():
    """The definition of DrQ's shift: pad by replication, crop at offset (pad - dy, pad - dx)."""
    img = torch.rand(5, 1, H, W, generator=gen(3))
    ph, pw = shift_pad(H, W)
    dy, dx = draw_shifts(5, (ph, pw), gen(4), "cpu")
    padded = torch.nn.functional.pad(img, (pw, pw, ph, ph), mode="replicate")
    want = torch.stack([padded[b, :, ph - dy[b]:ph - dy[b] + H, pw - dx[b]:pw - dx[b] + W]
                        for b in range(5)])
    assert torch.equal(shift_images(img, dy, dx), want)


def test_random_shift_draws_stay_within_the_pad_and_cover_it():
    dy, dx = draw_shifts(4000, (3, 6), gen(1), "cpu")
    assert dy.min() == -3 and dy.max() == 3 and dx.min() == -6 and dx.max() == 6


def test_s_and_next_get_the_same_shift():
    """Row b of s and of s' move by the same (dy, dx): shifting s' = s reproduces s's output."""
    td = batch()
    same = td["pixels"].clone()
    a, b = random_shift(td["pixels"], same, gen(5))
    assert torch.equal(a, b)
    # and with different images, each equals shift_images with the one drawn shift
    a, b = random_shift(td["pixels"], td["next", "pixels"], gen(6))
    dy, dx = draw_shifts(len(td), shift_pad(H, W), gen(6), "cpu")
    assert torch.equal(a, shift_images(td["pixels"], dy, dx))
    assert torch.equal(b, shift_images(td["next", "pixels"], dy, dx))
    assert (dy != 0).any() and (dx != 0).any()


def test_photometric_keeps_the_range_and_is_monotone():
    """For every draw the value map is non-decreasing over the 256 gray levels and stays in
    [0, 255]; float images stay in [0, 1]; extreme draws saturate instead of wrapping."""
    levels = torch.arange(256, dtype=torch.uint8).reshape(1, 1, 16, 16).expand(64, 1, 16, 16).clone()
    g = gen(2)
    for ranges in (PhotometricRanges(), PhotometricRanges((0.3, 3.0), (0.3, 3.0), (0.3, 3.0))):
        out, _ = random_photometric(levels, None, g, ranges)
        assert out.dtype == torch.uint8
        flat = out.reshape(64, 256).int()
        assert (flat.diff(dim=1) >= 0).all()
        f, _ = random_photometric(levels.float() / 255, None, g, ranges)
        assert f.dtype == torch.float32 and f.min() >= 0 and f.max() <= 1
        assert (f.reshape(64, 256).diff(dim=1) >= 0).all()
    bright = photometric_images(levels[:1], torch.tensor([3.0]), torch.tensor([1.0]), torch.tensor([1.0]))
    assert bright.max() == 255 and bright.reshape(-1)[-1] == 255 and bright.reshape(-1)[0] == 0


def test_photometric_formula_and_identity():
    """B = C = Gamma = 1 is the identity; the uint8 lookup table is the float formula rounded."""
    td = batch(8)
    one = torch.ones(8)
    assert torch.equal(photometric_images(td["pixels"], one, one, one), td["pixels"])
    b, c, gm = torch.full((8,), 1.1), torch.full((8,), 0.9), torch.full((8,), 1.2)
    u = td["pixels"].float() / 255
    want = (1.1 * (0.5 + 0.9 * (u ** 1.2 - 0.5))).clamp(0, 1)
    got = photometric_images(td["pixels"], b, c, gm)
    assert torch.equal(got, (want * 255).round().to(torch.uint8))
    assert torch.allclose(photometric_images(u, b, c, gm), want)


def test_lookup_table_paths_agree():
    """cv2.LUT per row (the CPU path) and the flat-table index_select (other devices) are the
    same map: out[b, i] = lut[b, x[b, i]]."""
    g = gen(4)
    x = torch.randint(0, 256, (6, 500), dtype=torch.uint8, generator=g)
    lut = torch.randint(0, 256, (6, 256), dtype=torch.uint8, generator=g)
    want = torch.stack([lut[b][x[b].long()] for b in range(6)])
    assert torch.equal(apply_luts(x, lut, use_cv2=True), want)
    assert torch.equal(apply_luts(x, lut, use_cv2=False), want)


def test_photometric_s_and_next_share_the_draw():
    td = batch()
    a, b = random_photometric(td["pixels"], td["pixels"].clone(), gen(9))
    assert torch.equal(a, b) and not torch.equal(a, td["pixels"])


def test_augment_batch_is_deterministic_under_a_seed_and_leaves_labels():
    td0 = batch(32)
    out1 = augment_batch(td0.clone(), ["shift", "photometric"], gen(11))
    out2 = augment_batch(td0.clone(), ["shift", "photometric"], gen(11))
    out3 = augment_batch(td0.clone(), ["shift", "photometric"], gen(12))
    assert torch.equal(out1["pixels"], out2["pixels"])
    assert torch.equal(out1["next", "pixels"], out2["next", "pixels"])
    assert not torch.equal(out1["pixels"], out3["pixels"])
    assert torch.equal(out1["next", "cumulant"], td0["next", "cumulant"])
    assert torch.equal(out1["speed"], td0["speed"])
    assert out1["pixels"].shape == (32, 1, H, W) and out1["pixels"].dtype == torch.uint8
    # shift then photometric: the documented order of draws from one generator
    g = gen(11)
    p, n = random_shift(td0["pixels"], td0["next", "pixels"], g)
    p, n = random_photometric(p, n, g)
    assert torch.equal(out1["pixels"], p) and torch.equal(out1["next", "pixels"], n)
    # s only (a batch sampled without s')
    only = augment_batch(TensorDict({"pixels": td0["pixels"].clone()}, [32]), ["shift"], gen(11))
    assert torch.equal(only["pixels"], random_shift(td0["pixels"], None, gen(11))[0])


def test_names_and_bad_input_are_refused_clearly():
    assert split_augmentations(["flip", "shift", "photometric"]) == (True, ("shift", "photometric"))
    assert split_augmentations(["photometric", "shift"]) == (False, ("shift", "photometric"))
    with pytest.raises(ValueError, match=r"algo.gvf.augment: unknown augmentation\(s\) \['crop'\]"):
        split_augmentations(["flip", "crop"], "algo.gvf.augment")
    with pytest.raises(ValueError, match="twice"):
        split_augmentations(["shift", "shift"])
    with pytest.raises(ValueError, match="replay"):
        augment_batch(batch(), ["flip"], gen())
    with pytest.raises(TypeError, match="uint8 or floating"):
        random_shift(torch.zeros(2, 1, H, W, dtype=torch.int32), None, gen())
    with pytest.raises(ValueError, match=r"\(B, C, H, W\)"):
        random_photometric(torch.zeros(1, H, W, dtype=torch.uint8), None, gen())
    with pytest.raises(ValueError, match="low <= high"):
        PhotometricRanges(gamma=(1.2, 0.8))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_on_the_gpu_same_result_stays_on_device():
    """On a CUDA batch with a CUDA generator: everything stays on the device, seeded draws
    repeat, and the result equals the CPU functions given the same draws."""
    td = batch(16).to("cuda")
    g = torch.Generator(device="cuda")
    out = augment_batch(td.clone(), ["shift", "photometric"], g.manual_seed(3))
    again = augment_batch(td.clone(), ["shift", "photometric"], g.manual_seed(3))
    assert out["pixels"].device.type == "cuda"
    assert torch.equal(out["pixels"], again["pixels"])
    dy, dx = draw_shifts(16, shift_pad(H, W), g.manual_seed(3), "cuda")
    cpu = shift_images(td["pixels"].cpu(), dy.cpu(), dx.cpu())
    assert torch.equal(shift_images(td["pixels"], dy, dx).cpu(), cpu)
    with pytest.raises(ValueError, match="generator is on cpu"):
        random_shift(td["pixels"], None, gen())
