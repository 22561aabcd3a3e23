"""Dataset classes over tiny fake trees in the layouts of the public downloads."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from stereo_fakes import H, W, disparity, make_folder, make_kitti, make_sceneflow, make_sintel, rgb_image, save_pfm

from easnet_search.data import (
    KITTI2012,
    KITTI2015,
    Interleaved,
    SceneFlow,
    SceneFlowSample,
    Sintel,
    StereoFolder,
    SyntheticStereo,
    make_dataset,
)


def check_item(item: dict[str, torch.Tensor], size: tuple[int, int] = (H, W)) -> None:
    assert set(item) == {"left", "right", "disp"}
    for key in ("left", "right"):
        assert item[key].shape == (3, *size) and item[key].dtype == torch.float32
        assert 0.0 <= float(item[key].min()) and float(item[key].max()) <= 1.0
    assert item["disp"].shape == size and item["disp"].dtype == torch.float32
    assert float(item["disp"].min()) >= 0.0


@pytest.mark.parametrize("nested", [True, False], ids=["subset-folders", "merged"])
def test_sceneflow_splits(tmp_path: Path, nested: bool) -> None:
    root = make_sceneflow(tmp_path / "sf", nested=nested)
    train = SceneFlow(root)
    test = SceneFlow(root, split="test")
    # FlyingThings3D TRAIN (2) + Monkaa (2) + Driving (2); test is FlyingThings3D TEST only.
    assert len(train) == 6 and len(test) == 2
    assert all("TEST" in str(s[0]) for s in test.samples)
    assert not any("TEST" in str(s[0]) for s in train.samples)
    item = train[0]
    check_item(item)
    # The first sample is FlyingThings3D TRAIN/A/0000/left/0006 (seed 0).
    np.testing.assert_array_equal(item["disp"].numpy(), disparity(0))
    np.testing.assert_allclose(item["left"].numpy(), rgb_image(0).transpose(2, 0, 1) / 255.0, atol=1e-6)
    assert len(SceneFlow(root, subsets=("monkaa",))) == 2
    assert len(SceneFlow(root, subsets=("FlyingThings3D",))) == 2


def test_sceneflow_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="missing_root"):
        SceneFlow(tmp_path / "missing_root")
    root = make_sceneflow(tmp_path / "sf")
    with pytest.raises(ValueError, match="no test split"):
        SceneFlow(root, split="test", subsets=("monkaa",))
    with pytest.raises(ValueError, match="subsets"):
        SceneFlow(root, subsets=("kitti",))
    with pytest.raises(FileNotFoundError, match="frames_cleanpass"):
        SceneFlow(root, pass_="cleanpass")
    (root / "driving" / "disparity" / "15mm_focallength/scene_forwards/fast/left/0007.pfm").unlink()
    with pytest.raises(FileNotFoundError, match="0007.pfm"):
        SceneFlow(root)
    empty = tmp_path / "empty"
    (empty / "frames_finalpass" / "TRAIN").mkdir(parents=True)
    (empty / "disparity" / "TRAIN").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="no stereo pairs"):
        SceneFlow(empty, subsets=("flyingthings3d",))


@pytest.mark.parametrize(
    ("cls", "folders"),
    [(KITTI2015, ("image_2", "image_3", "disp_occ_0")), (KITTI2012, ("colored_0", "colored_1", "disp_occ"))],
)
def test_kitti(tmp_path: Path, cls: type, folders: tuple[str, str, str]) -> None:
    root = make_kitti(tmp_path / "kitti", *folders)
    ds = cls(root)
    assert len(ds) == 2  # the *_11 frames are not pairs
    item = ds[1]
    check_item(item)
    expected = disparity(1)
    expected[0, :3] = 0.0
    np.testing.assert_array_equal(item["disp"].numpy(), expected)
    with pytest.raises(FileNotFoundError, match=folders[2]):
        cls(make_kitti(tmp_path / "no_disp", folders[0], folders[1], folders[2], split="testing"))
    testing = cls(tmp_path / "no_disp", split="testing")
    assert len(testing) == 2 and float(testing[0]["disp"].abs().max()) == 0.0
    with pytest.raises(FileNotFoundError, match="nowhere"):
        cls(tmp_path / "nowhere")


def test_sintel(tmp_path: Path) -> None:
    root = make_sintel(tmp_path / "sintel")
    for pass_ in ("clean", "final"):
        ds = Sintel(root, pass_=pass_)
        assert len(ds) == 2
        check_item(ds[0])
        np.testing.assert_allclose(ds[1]["disp"].numpy(), disparity(1), atol=1e-4)
    with pytest.raises(ValueError, match="pass_"):
        Sintel(root, pass_="albedo")
    with pytest.raises(FileNotFoundError, match="nowhere"):
        Sintel(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="disparities"):
        Sintel(make_folder(tmp_path / "other"))


def test_stereo_folder(tmp_path: Path) -> None:
    root = make_folder(tmp_path / "folder")
    ds = StereoFolder(root)
    assert len(ds) == 2
    check_item(ds[0])
    np.testing.assert_array_equal(ds[0]["disp"].numpy(), disparity(0))  # a.pfm
    np.testing.assert_array_equal(ds[1]["disp"].numpy(), disparity(1))  # b.png, 16-bit KITTI style
    (root / "right" / "b.png").unlink()
    with pytest.raises(FileNotFoundError, match="right"):
        StereoFolder(root)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        StereoFolder(tmp_path / "nowhere")


def test_stereo_folder_without_disparity(tmp_path: Path) -> None:
    root = make_folder(tmp_path / "folder")
    for p in (root / "disp").iterdir():
        p.unlink()
    (root / "disp").rmdir()
    with pytest.raises(FileNotFoundError, match="disp"):
        StereoFolder(root)
    ds = StereoFolder(root, with_disp=False)
    assert float(ds[0]["disp"].abs().max()) == 0.0


def test_size_mismatch_names_files(tmp_path: Path) -> None:
    root = make_folder(tmp_path / "folder")
    save_pfm(root / "disp" / "a.pfm", np.ones((H + 1, W), np.float32))
    with pytest.raises(ValueError, match="a.pfm"):
        StereoFolder(root)[0]


def test_sceneflow_sample(sample_dir: Path) -> None:
    ds = SceneFlowSample()
    assert len(ds) == 1
    item = ds[0]
    check_item(item, (540, 960))
    assert 1.0 < float(item["disp"].min()) and float(item["disp"].max()) < 156.0
    assert len(SceneFlowSample(sample_dir)) == 1


def test_sceneflow_sample_missing(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nowhere"):
        SceneFlowSample(tmp_path / "nowhere")
    (tmp_path / "partial").mkdir()
    with pytest.raises(FileNotFoundError, match="left.png"):
        SceneFlowSample(tmp_path / "partial")


def test_sceneflow_sample_missing_names_every_place_looked(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv("EASNET_SAMPLE_DIR", raising=False)
    monkeypatch.chdir(tmp_path)  # no ../shared beside it
    monkeypatch.setattr("easnet_search.data.datasets.sample_candidates", lambda: [tmp_path / "a", tmp_path / "b"])
    with pytest.raises(FileNotFoundError) as info:
        SceneFlowSample()
    message = str(info.value)
    assert str(tmp_path / "a") in message and str(tmp_path / "b") in message and "EASNET_SAMPLE_DIR" in message


def test_sample_candidates_start_beside_the_working_directory(tmp_path: Path, monkeypatch) -> None:
    from easnet_search.data.datasets import sample_candidates

    monkeypatch.chdir(tmp_path)
    assert sample_candidates()[0] == tmp_path.resolve().parent / "shared" / "data" / "sceneflow-sample"


def test_make_dataset(tmp_path: Path) -> None:
    assert isinstance(
        make_dataset("kitti2015:" + str(make_kitti(tmp_path / "k15", "image_2", "image_3", "disp_occ_0"))), KITTI2015
    )
    assert isinstance(
        make_dataset(f"kitti2012:{make_kitti(tmp_path / 'k12', 'colored_0', 'colored_1', 'disp_occ')}"), KITTI2012
    )
    assert isinstance(make_dataset(f"sintel:{make_sintel(tmp_path / 'sintel')}"), Sintel)
    assert isinstance(make_dataset(f"folder:{make_folder(tmp_path / 'folder')}"), StereoFolder)
    assert isinstance(make_dataset(f"sceneflow:{make_sceneflow(tmp_path / 'sf')}"), SceneFlow)
    synthetic = make_dataset("synthetic")
    assert isinstance(synthetic, SyntheticStereo) and len(synthetic) > 0
    assert len(make_dataset("synthetic:7")) == 7
    with pytest.raises(ValueError, match="kitti2015.*sceneflow-sample.*synthetic"):
        make_dataset("middlebury:/data")
    with pytest.raises(ValueError, match="needs a root"):
        make_dataset("kitti2015")
    with pytest.raises(FileNotFoundError, match="nowhere"):
        make_dataset(f"sceneflow:{tmp_path / 'nowhere'}")


def test_make_dataset_sample(sample_dir: Path) -> None:
    assert isinstance(make_dataset("sceneflow-sample"), SceneFlowSample)


class _Items(torch.utils.data.Dataset):
    """A dataset whose items name themselves."""

    def __init__(self, name: str, n: int) -> None:
        self.name, self.n = name, n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> str:
        if not 0 <= i < self.n:
            raise IndexError(i)
        return f"{self.name}{i}"


def test_interleaved_takes_datasets_in_turn_up_to_the_shortest() -> None:
    """Item i is item i // n of dataset i % n, and the length stops where the shortest dataset ends."""
    mixed = Interleaved([_Items("a", 3), _Items("b", 5)])
    assert len(mixed) == 6
    assert [mixed[i] for i in range(len(mixed))] == ["a0", "b0", "a1", "b1", "a2", "b2"]


def test_interleaved_needs_a_dataset() -> None:
    with pytest.raises(ValueError, match="at least one dataset"):
        Interleaved([])
