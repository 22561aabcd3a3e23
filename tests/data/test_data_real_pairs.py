"""The real-pairs folder reader on tiny folders written in tmp_path: files, masks, inf, names, and its errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from real_pairs_fakes import SIZE, make_real_pairs, write_pair

from easnet_search.data import make_dataset
from easnet_search.data.real_pairs import (
    ENV_VAR,
    RealPairDamaged,
    RealPairs,
    RealPairsError,
    RealPairsMissing,
    dataset_name,
    default_real_pairs_path,
    load_real_pair,
    load_real_pairs,
    pair_folders,
)


def test_reads_every_pair_folder_sorted_with_datasets(tmp_path: Path) -> None:
    pairs = load_real_pairs(make_real_pairs(tmp_path))
    assert [p.name for p in pairs] == sorted(p.name for p in pairs)
    assert [p.dataset for p in pairs] == ["ETH3D", "KITTI", "Middlebury", "FlyingThings3D"]
    assert [p.real for p in pairs] == [True, True, True, False]
    for p in pairs:
        assert p.size == SIZE and p.left.shape == (3, *SIZE) and p.right.shape == (3, *SIZE)
        assert p.disp.dtype == p.left.dtype and 0.0 <= float(p.left.min()) and float(p.left.max()) <= 1.0
    assert [p.nonocc is not None for p in pairs] == [False, False, True, False]


def test_inf_is_no_ground_truth(tmp_path: Path) -> None:
    gt = np.full(SIZE, 5.0, np.float32)
    gt[0, :4] = np.inf
    gt[1, :2] = np.nan
    gt[2, :3] = -1.0
    pair = load_real_pair(write_pair(tmp_path / "kitti2015-x", gt))
    disp = pair.disp.numpy()
    assert (disp[0, :4] == 0).all() and (disp[1, :2] == 0).all() and (disp[2, :3] == 0).all()
    assert int((disp > 0).sum()) == SIZE[0] * SIZE[1] - 9 and np.isfinite(disp).all()


def test_mask_is_true_only_where_255(tmp_path: Path) -> None:
    mask = np.zeros(SIZE, bool)
    mask[5:10, 20:30] = True
    pair = load_real_pair(write_pair(tmp_path / "middlebury2014Q-x", 8.0, "middlebury2014Q", mask=mask))
    np.testing.assert_array_equal(pair.nonocc.numpy(), mask)
    assert set(pair.sample()) == {"left", "right", "disp", "nonocc"}


def test_mask_value_128_is_not_visible(tmp_path: Path) -> None:
    from PIL import Image

    folder = write_pair(tmp_path / "middlebury2014Q-x", 8.0, "middlebury2014Q")
    raw = np.full(SIZE, 255, np.uint8)
    raw[0, :7] = 128  # MiddEval3's "occluded"
    Image.fromarray(raw).save(folder / "mask-nonocc.png")
    assert int((~load_real_pair(folder).nonocc).sum()) == 7


@pytest.mark.parametrize(
    ("raw", "name"),
    [
        ("eth3d", "ETH3D"),
        ("kitti2015", "KITTI"),
        ("kitti2012", "KITTI"),
        ("middlebury2005", "Middlebury"),
        ("Middlebury2014Q", "Middlebury"),
        ("sceneflow-flyingthings3d", "FlyingThings3D"),
        ("holopix50k", "holopix50k"),
    ],
)
def test_dataset_names(raw: str, name: str) -> None:
    assert dataset_name(raw) == name


def test_without_source_json_the_folder_name_names_the_dataset(tmp_path: Path) -> None:
    pair = load_real_pair(write_pair(tmp_path / "middlebury2005-Reindeer", 8.0, dataset=None))
    assert pair.dataset == "Middlebury" and pair.source == {} and pair.real


def test_a_pair_folder_given_directly_is_one_pair(tmp_path: Path) -> None:
    folder = write_pair(tmp_path / "eth3d-a", 8.0, "eth3d")
    assert pair_folders(folder) == [folder]


def test_folders_without_pair_files_are_skipped(tmp_path: Path) -> None:
    make_real_pairs(tmp_path)
    (tmp_path / "notes").mkdir()
    (tmp_path / ".cache").mkdir()
    assert len(pair_folders(tmp_path)) == 4


def test_limit_and_dataset_spec(tmp_path: Path) -> None:
    root = make_real_pairs(tmp_path)
    assert len(load_real_pairs(root, limit=2)) == 2
    ds = make_dataset(f"real-pairs:{root}")
    assert isinstance(ds, RealPairs) and len(ds) == 4
    assert set(ds[2]) == {"left", "right", "disp", "nonocc"} and set(ds[0]) == {"left", "right", "disp"}


def test_default_folder_from_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = make_real_pairs(tmp_path / "pairs")
    monkeypatch.setenv(ENV_VAR, str(root))
    assert default_real_pairs_path() == root
    assert len(make_dataset("real-pairs")) == 4


def test_missing_folder_names_it_and_what_it_expects(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(RealPairsMissing, match=r"nope.*left\.png, right\.png, disp\.pfm"):
        load_real_pairs(tmp_path / "nope")
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "gone"))
    with pytest.raises(RealPairsMissing, match=f"gone.*{ENV_VAR}"):
        load_real_pairs()


def test_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(RealPairsMissing, match="no pair folder"):
        load_real_pairs(tmp_path)


@pytest.mark.parametrize("name", ["right.png", "disp.pfm", "left.png"])
def test_missing_file_names_the_file(tmp_path: Path, name: str) -> None:
    folder = write_pair(tmp_path / "eth3d-a", 8.0, "eth3d")
    (folder / name).unlink()
    with pytest.raises(RealPairsMissing, match=name.replace(".", r"\.")) as info:
        load_real_pairs(tmp_path)
    assert isinstance(info.value, FileNotFoundError) and isinstance(info.value, RealPairsError)


def _damage(folder: Path, name: str) -> None:
    if name == "disp.pfm-truncated":
        data = (folder / "disp.pfm").read_bytes()
        (folder / "disp.pfm").write_bytes(data[: len(data) // 2])
    elif name == "disp.pfm-colour":
        from easnet_search.data.readers import write_pfm

        write_pfm(folder / "disp.pfm", np.ones((*SIZE, 3), np.float32))
    elif name == "disp.pfm-all-inf":
        from easnet_search.data.readers import write_pfm

        write_pfm(folder / "disp.pfm", np.full(SIZE, np.inf, np.float32))
    elif name == "disp.pfm-size":
        from easnet_search.data.readers import write_pfm

        write_pfm(folder / "disp.pfm", np.ones((SIZE[0], SIZE[1] - 1), np.float32))
    elif name == "right.png-size":
        from PIL import Image

        Image.fromarray(np.zeros((SIZE[0] + 1, SIZE[1], 3), np.uint8)).save(folder / "right.png")
    elif name == "mask-nonocc.png-rgb":
        from PIL import Image

        Image.fromarray(np.zeros((*SIZE, 3), np.uint8)).save(folder / "mask-nonocc.png")
    elif name == "source.json-bad":
        (folder / "source.json").write_text("{not json")
    elif name == "source.json-no-dataset":
        (folder / "source.json").write_text(json.dumps({"scene": "x"}))
    else:
        (folder / name).write_bytes(b"\x89PNG\r\n\x1a\n garbage")


@pytest.mark.parametrize(
    "damage",
    [
        "left.png",
        "right.png",
        "disp.pfm-truncated",
        "disp.pfm-colour",
        "disp.pfm-all-inf",
        "disp.pfm-size",
        "right.png-size",
        "mask-nonocc.png-rgb",
        "source.json-bad",
        "source.json-no-dataset",
    ],
)
def test_damaged_file_names_the_file(tmp_path: Path, damage: str) -> None:
    folder = write_pair(tmp_path / "middlebury2014Q-a", 8.0, "middlebury2014Q", mask=np.ones(SIZE, bool))
    _damage(folder, damage)
    name = damage.split("-")[0] if not damage.startswith("mask") else "mask-nonocc.png"
    with pytest.raises(RealPairDamaged, match=name.replace(".", r"\.")) as info:
        load_real_pairs(tmp_path)
    assert str(folder) in str(info.value) and isinstance(info.value, OSError)
