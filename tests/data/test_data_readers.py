"""PFM, KITTI, Sintel and image readers."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from stereo_fakes import H, W, disparity, encode_sintel, save_kitti, save_sintel

from easnet_search.data.readers import (
    read_disparity,
    read_image,
    read_kitti_disparity,
    read_pfm,
    read_sintel_disparity,
    write_pfm,
)


def test_sceneflow_sample_pfm(sample_dir: Path) -> None:
    disp = read_pfm(sample_dir / "disp.pfm")
    assert disp.shape == (540, 960)
    assert disp.dtype == np.float32
    assert np.isfinite(disp).all()
    assert 1.0 < disp.min() < 1.5
    assert 150.0 < disp.max() < 156.0


def test_pfm_round_trip_grey_and_colour(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    grey = rng.normal(size=(5, 7)).astype(np.float32)
    colour = rng.normal(size=(4, 3, 3)).astype(np.float32)
    write_pfm(tmp_path / "g.pfm", grey)
    write_pfm(tmp_path / "c.pfm", colour)
    np.testing.assert_array_equal(read_pfm(tmp_path / "g.pfm"), grey)
    np.testing.assert_array_equal(read_pfm(tmp_path / "c.pfm"), colour)
    assert (tmp_path / "g.pfm").read_bytes().startswith(b"Pf\n7 5\n-1.0\n")


def test_write_pfm_is_atomic_and_overwrites(tmp_path: Path) -> None:
    path = tmp_path / "d.pfm"
    write_pfm(path, np.zeros((2, 2), np.float32))
    write_pfm(path, np.ones((3, 2), np.float32))
    assert read_pfm(path).shape == (3, 2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.pfm"]  # no temporary file left behind


def test_pfm_big_endian_bottom_up(tmp_path: Path) -> None:
    # Hand-made file: positive scale = big-endian, and the first stored row is the image's bottom row.
    path = tmp_path / "be.pfm"
    path.write_bytes(b"Pf \n2 2 \n1.0\n" + struct.pack(">4f", 3.0, 4.0, 1.0, 2.0))
    np.testing.assert_array_equal(read_pfm(path), np.array([[1.0, 2.0], [3.0, 4.0]], np.float32))


@pytest.mark.parametrize(
    ("scale", "order"),
    [(-1.0, "<"), (-0.5, "<"), (1.0, ">"), (2.5, ">")],
    ids=["little-1", "little-half", "big-1", "big-2.5"],
)
def test_pfm_scale_sign_is_the_byte_order(tmp_path: Path, scale: float, order: str) -> None:
    # rows stored bottom-up; the scale's sign picks the byte order and its magnitude is ignored; inf survives
    path = tmp_path / "e.pfm"
    stored = [7.0, np.inf, 9.5, 1.25, -2.0, 3.0]  # bottom row, then top row
    path.write_bytes(f"Pf\n3 2\n{scale}\n".encode() + struct.pack(f"{order}6f", *stored))
    expected = np.array([[1.25, -2.0, 3.0], [7.0, np.inf, 9.5]], np.float32)
    np.testing.assert_array_equal(read_pfm(path), expected)


def test_kitti_16_bit_png_values(tmp_path: Path) -> None:
    # the full 16-bit range: 0 (invalid), 1/256, 255 and 255 + 255/256 (the largest KITTI disparity)
    raw = np.array([[0, 1, 256 * 255, 65535]], np.uint16)
    Image.fromarray(raw).save(tmp_path / "k16.png")
    assert Image.open(tmp_path / "k16.png").mode.startswith("I")
    np.testing.assert_array_equal(
        read_kitti_disparity(tmp_path / "k16.png"), np.array([[0.0, 1 / 256, 255.0, 65535 / 256]], np.float32)
    )


@pytest.mark.parametrize(
    "content",
    [
        b"P6\n2 2\n255\n" + bytes(12),
        b"Pf\n2\n-1.0\n" + bytes(16),
        b"Pf\n2 2\n0\n" + bytes(16),
        b"Pf\n2 2\n-1.0\n" + bytes(8),
    ],
    ids=["wrong-magic", "missing-height", "zero-scale", "truncated"],
)
def test_malformed_pfm_names_file(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.pfm"
    path.write_bytes(content)
    with pytest.raises(ValueError, match="bad.pfm"):
        read_pfm(path)


def test_missing_files_raise_file_not_found(tmp_path: Path) -> None:
    for reader in (read_pfm, read_image, read_kitti_disparity, read_sintel_disparity, read_disparity):
        with pytest.raises(FileNotFoundError, match="nope"):
            reader(tmp_path / "nope.png")


def test_write_pfm_rejects_bad_shapes(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="x.pfm"):
        write_pfm(tmp_path / "x.pfm", np.zeros((2, 2, 2), np.float32))


def test_kitti_disparity(tmp_path: Path) -> None:
    disp = disparity(0)
    disp[1, 2] = 0.0
    save_kitti(tmp_path / "k.png", disp)
    out = read_kitti_disparity(tmp_path / "k.png")
    assert out.dtype == np.float32 and out.shape == (H, W)
    np.testing.assert_array_equal(out, disp)
    assert out[1, 2] == 0.0
    np.testing.assert_array_equal(read_disparity(tmp_path / "k.png"), disp)


def test_kitti_rejects_8bit(tmp_path: Path) -> None:
    Image.fromarray(np.zeros((H, W), np.uint8)).save(tmp_path / "eight.png")
    with pytest.raises(ValueError, match="eight.png.*16-bit"):
        read_kitti_disparity(tmp_path / "eight.png")


def test_sintel_disparity(tmp_path: Path) -> None:
    disp = np.array([[0.0, 4.0, 1.5, 1023.25], [0.015625, 100.0 + 2.0**-14, 7.75, 3.0]], np.float32)
    save_sintel(tmp_path / "s.png", disp)
    assert encode_sintel(np.array([5.0]))[0].tolist() == [1, 64, 0]  # 5 = 1 * 4 + 64 / 2**6
    np.testing.assert_allclose(read_sintel_disparity(tmp_path / "s.png"), disp, atol=1e-5)


def test_disparity_png_rgb_asks_for_sintel_reader(tmp_path: Path) -> None:
    save_sintel(tmp_path / "s.png", disparity(0))
    with pytest.raises(ValueError, match="read_sintel_disparity"):
        read_disparity(tmp_path / "s.png")
    with pytest.raises(ValueError, match=r"\.exr"):
        read_disparity(tmp_path / "d.exr")


def test_read_disparity_pfm(tmp_path: Path) -> None:
    write_pfm(tmp_path / "d.pfm", disparity(3))
    np.testing.assert_array_equal(read_disparity(tmp_path / "d.pfm"), disparity(3))
    write_pfm(tmp_path / "c.pfm", np.zeros((2, 2, 3), np.float32))
    with pytest.raises(ValueError, match="c.pfm.*single-channel"):
        read_disparity(tmp_path / "c.pfm")


def test_read_image_modes(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    rgba = rng.integers(0, 256, (H, W, 4), dtype=np.uint8)
    Image.fromarray(rgba).save(tmp_path / "rgba.png")
    out = read_image(tmp_path / "rgba.png")
    assert out.shape == (3, H, W) and out.dtype == np.float32
    np.testing.assert_allclose(out, rgba[..., :3].transpose(2, 0, 1) / 255.0, atol=1e-6)

    grey = rng.integers(0, 256, (H, W), dtype=np.uint8)
    Image.fromarray(grey).save(tmp_path / "grey.png")
    out = read_image(tmp_path / "grey.png")
    assert out.shape == (3, H, W)
    np.testing.assert_allclose(out, np.repeat(grey[None] / 255.0, 3, axis=0), atol=1e-6)

    grey16 = rng.integers(0, 65536, (H, W)).astype(np.uint16)
    Image.fromarray(grey16).save(tmp_path / "grey16.png")
    out = read_image(tmp_path / "grey16.png")
    assert out.shape == (3, H, W) and 0.0 <= out.min() and out.max() <= 1.0
    np.testing.assert_allclose(out[1], grey16 / 65535.0, atol=1e-6)


def test_read_image_rejects_non_image(tmp_path: Path) -> None:
    (tmp_path / "x.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="x.png"):
        read_image(tmp_path / "x.png")
