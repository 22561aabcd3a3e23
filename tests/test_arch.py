"""The search-space type ``Arch``: encoding, validation, canonical form, ids, sampling, presets."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest
from shared_data import SHARED, missing_reason

from easnet_search import Arch

KERNELS = (3, 5, 7)
EXPANDS = (2, 4, 6, 8)
DEPTHS = (2, 3, 4)
SCALES = (2, 3, 4)

SPEC = SHARED / "design" / "ARCHITECTURE.md"

# ARCHITECTURE.md, "Fidelity target": preset -> (K, W, D, S)
PRESET_TABLE = {"L": (7, 8, 4, 4), "M": (7, 8, 2, 4), "S": (3, 2, 2, 2)}

SAMPLED = [Arch.sample(np.random.default_rng(seed)) for seed in range(8)]
PRESETS = [Arch.preset(name) for name in "LMS"]


def _arch_ids(archs: list[Arch]) -> list[str]:
    return [a.summary() for a in archs]


def _good() -> dict:
    return Arch.preset("L").to_json()


# ---------------------------------------------------------------- JSON ----------------------------------------------


@pytest.mark.parametrize("arch", PRESETS + SAMPLED, ids=_arch_ids(PRESETS + SAMPLED))
def test_json_round_trip_dict_and_string(arch: Arch) -> None:
    data = arch.to_json()
    assert set(data) == {"ks", "e", "d", "s"} | ({"r"} if arch.r != 2 else set())  # r = 2 keeps the old form
    assert len(data["ks"]) == 16 and len(data["e"]) == 16 and len(data["d"]) == 4
    # plain Python types: json.dumps must work and the values must be exact ints
    text = json.dumps(data)
    assert all(type(v) is int for v in data["ks"] + data["e"] + data["d"] + [data["s"]])
    back_dict = Arch.from_json(data)
    back_str = Arch.from_json(text)
    # field-by-field, not only canonical equality: the encoding keeps skipped choices too
    assert back_dict.to_json() == data
    assert back_str.to_json() == data
    assert back_dict == arch and back_str == arch
    assert back_dict.id == arch.id


def test_refinement_depth_is_optional_in_json_and_keeps_r2_ids() -> None:
    """``r`` defaults to 2; the JSON form and id of every r = 2 arch are what they were before r existed."""
    # ids computed with the code of commit a5d6e01 (before r): caches, tables and accuracy CSVs keep working
    pinned = {"L": "87135493114e480e", "M": "e9f48bc953a54270", "S": "97204a45a6f7b5a6"}
    assert {name: Arch.preset(name).id for name in "LMS"} == pinned
    assert Arch.uniform(5, 4, 3, 3).id == "8c14620395801eee"
    base = Arch.preset("S").to_json()
    assert Arch.from_json(base).r == 2 and Arch.from_json({**base, "r": 2}) == Arch.preset("S")
    for r in (0, 1):
        arch = Arch.from_json({**base, "r": r})
        assert arch.r == r and arch.to_json()["r"] == r and Arch.from_json(json.dumps(arch.to_json())) == arch
        assert arch != Arch.preset("S") and arch.id != Arch.preset("S").id
        assert arch.summary() == f"{Arch.preset('S').summary()} R{r}"
        assert arch.canonical().r == r and arch.with_refinement(2) == Arch.preset("S")
    for bad in (3, -1, "1", 1.0, True, None):
        with pytest.raises(ValueError, match="r"):
            Arch.from_json({**base, "r": bad})


def test_sample_draws_every_refinement_depth() -> None:
    rng = np.random.default_rng(0)
    assert {Arch.sample(rng).r for _ in range(60)} == {0, 1, 2}


@pytest.mark.parametrize("arch", PRESETS + SAMPLED[:3], ids=_arch_ids(PRESETS + SAMPLED[:3]))
def test_parse_accepts_preset_json_string_and_file(arch: Arch, tmp_path: Path) -> None:
    path = tmp_path / "arch.json"
    path.write_text(json.dumps(arch.to_json()))
    assert Arch.parse(json.dumps(arch.to_json())).to_json() == arch.to_json()
    assert Arch.parse(str(path)).to_json() == arch.to_json()


def test_parse_takes_the_arch_of_a_saved_subnetworks_record(tmp_path: Path) -> None:
    from easnet_search import EASNet

    arch = SAMPLED[0]
    net = EASNet()
    net.extract(arch, recalibrate=None).save(tmp_path / "sub.safetensors")
    assert Arch.parse(str(tmp_path / "sub.json")) == arch  # what --save-weights writes beside its weights
    (tmp_path / "answer.json").write_text(json.dumps({"arch": arch.to_json(), "predicted_epe": 1.0}))
    assert Arch.parse(str(tmp_path / "answer.json")) == arch  # an easnet-search --json answer
    (tmp_path / "bad.json").write_text(json.dumps({"arch": {"ks": [3]}}))
    with pytest.raises(ValueError, match="missing"):
        Arch.parse(str(tmp_path / "bad.json"))


def test_parse_preset_names_case_insensitive() -> None:
    for name in "LMS":
        assert Arch.parse(name) == Arch.preset(name)
        assert Arch.parse(name.lower()) == Arch.preset(name)


@pytest.mark.parametrize("text", ["XL", "", "{not json", "/no/such/arch.json", "[1, 2]"])
def test_parse_rejects_garbage(text: str) -> None:
    with pytest.raises(ValueError):
        Arch.parse(text)


@pytest.mark.parametrize(
    "data",
    [
        "{not json",
        "[]",
        "7",
        {"ks": [7] * 16, "e": [8] * 16, "d": [4] * 4},  # missing s
        {"ks": [7] * 16, "e": [8] * 16, "d": [4] * 4, "s": 4, "extra": 1},
    ],
)
def test_from_json_rejects_bad_documents(data: object) -> None:
    with pytest.raises(ValueError):
        Arch.from_json(data)  # type: ignore[arg-type]


def test_numpy_ints_are_accepted_and_normalised() -> None:
    arch = Arch(ks=np.array([7] * 16), e=np.array([8] * 16, dtype=np.int32), d=np.array([4] * 4), s=np.int64(4))
    assert arch == Arch.largest()
    assert all(type(v) is int for v in arch.ks + arch.e + arch.d) and type(arch.s) is int
    json.dumps(arch.to_json())


def test_arch_is_frozen() -> None:
    arch = Arch.preset("S")
    with pytest.raises(dataclasses.FrozenInstanceError):
        arch.s = 3  # type: ignore[misc]


# ----------------------------------------------------------- validation ---------------------------------------------


def _replace(field: str, index: int | None, value: object) -> dict:
    data = _good()
    if index is None:
        data[field] = value
    else:
        data[field][index] = value
    return data


VALUE_ERRORS = [
    # (field, index or None, bad value, allowed)
    ("ks", 3, 4, KERNELS),
    ("ks", 0, 1, KERNELS),
    ("e", 5, 3, EXPANDS),
    ("e", 15, 10, EXPANDS),
    ("d", 2, 5, DEPTHS),
    ("d", 0, 1, DEPTHS),
    ("s", None, 5, SCALES),
    ("s", None, 1, SCALES),
    # wrong types: a string, a float, a bool, None
    ("ks", 0, "7", KERNELS),
    ("ks", 7, 7.0, KERNELS),
    ("e", 2, True, EXPANDS),
    ("d", 1, None, DEPTHS),
    ("s", None, "4", SCALES),
    ("s", None, 4.0, SCALES),
    ("s", None, True, SCALES),
    ("s", None, None, SCALES),
    # a whole field of the wrong type
    ("ks", None, None, KERNELS),
    ("e", None, "8" * 16, EXPANDS),
    ("d", None, 4, DEPTHS),
]


@pytest.mark.parametrize(("field", "index", "value", "allowed"), VALUE_ERRORS)
def test_invalid_values_name_field_and_allowed_values(field: str, index: int | None, value: object, allowed) -> None:
    data = _replace(field, index, value)
    for build in (lambda: Arch.from_json(data), lambda: Arch(**data)):
        with pytest.raises(ValueError) as info:
            build()
        msg = str(info.value)
        assert re.search(rf"\b{field}\b", msg), msg
        assert str(list(allowed)) in msg, msg


@pytest.mark.parametrize(("field", "length"), [("ks", 15), ("ks", 17), ("e", 15), ("e", 0), ("d", 3), ("d", 16)])
def test_wrong_lengths_name_field_and_expected_length(field: str, length: int) -> None:
    data = _good()
    data[field] = data[field][:1] * length
    with pytest.raises(ValueError) as info:
        Arch.from_json(data)
    msg = str(info.value)
    assert re.search(rf"\b{field}\b", msg), msg
    expected = 16 if field in ("ks", "e") else 4
    assert str(expected) in msg, msg


def test_bool_is_not_an_int_choice_even_where_value_matches() -> None:
    # True == 1 is not a valid choice anyway, but ensure bools are refused by type, not by luck
    data = _good()
    data["s"] = np.bool_(True)
    with pytest.raises(ValueError):
        Arch.from_json(data)


# -------------------------------------------------------------- presets ---------------------------------------------


def _table_from_spec() -> dict[str, tuple[int, int, int, int]]:
    rows = {}
    for line in SPEC.read_text().splitlines():
        m = re.match(r"^\|\s*EASNet-([LMS])\s*\|\s*(\d+)\s*\|\s*(\d+)\s*\|\s*(\d+)\s*\|\s*(\d+)\s*\|", line)
        if m:
            rows[m.group(1)] = tuple(int(m.group(i)) for i in range(2, 6))
    return rows


def test_preset_table_in_spec_matches_constants() -> None:
    if not SPEC.is_file():
        pytest.skip(missing_reason(SPEC, "the architecture document"))
    assert _table_from_spec() == PRESET_TABLE


@pytest.mark.parametrize("name", sorted(PRESET_TABLE))
def test_presets_match_architecture_table(name: str) -> None:
    k, w, d, s = PRESET_TABLE[name]
    arch = Arch.preset(name)
    assert arch.ks == (k,) * 16
    assert arch.e == (w,) * 16
    assert arch.d == (d,) * 4
    assert arch.s == s
    assert arch == Arch.uniform(k, w, d, s)
    assert Arch.preset(name.lower()) == arch


def test_largest_is_full_network() -> None:
    assert Arch.largest().to_json() == Arch.uniform(7, 8, 4, 4).to_json()
    assert Arch.largest() == Arch.preset("L")
    assert Arch.largest().active_blocks() == list(range(16))


@pytest.mark.parametrize("name", ["XL", "", "large", 3, None])
def test_unknown_preset_raises(name: object) -> None:
    with pytest.raises(ValueError):
        Arch.preset(name)  # type: ignore[arg-type]


# ------------------------------------------------------- canonical form and id --------------------------------------


def _active(arch: Arch) -> list[int]:
    return [u * 4 + b for u in range(arch.s) for b in range(arch.d[u])]


@pytest.mark.parametrize("arch", PRESETS + SAMPLED, ids=_arch_ids(PRESETS + SAMPLED))
def test_active_blocks(arch: Arch) -> None:
    assert arch.active_blocks() == _active(arch)


@pytest.mark.parametrize("arch", PRESETS + SAMPLED, ids=_arch_ids(PRESETS + SAMPLED))
def test_blocks_run_unit_by_unit_in_order(arch: Arch) -> None:
    blocks = list(arch.blocks())
    assert len(blocks) == sum(arch.d[: arch.s])
    # written out: unit by unit over the first S units, positions 0..d-1, block index = unit * 4 + position
    assert blocks == [(u, p, u * 4 + p) for u in range(arch.s) for p in range(arch.d[u])]
    assert [i for _, _, i in blocks] == arch.active_blocks()


def test_blocks_of_the_presets() -> None:
    assert len(list(Arch.preset("L").blocks())) == 16
    assert [i for _, _, i in Arch.preset("M").blocks()] == [0, 1, 4, 5, 8, 9, 12, 13]
    assert list(Arch.preset("S").blocks()) == [(0, 0, 0), (0, 1, 1), (1, 0, 4), (1, 1, 5)]


@pytest.mark.parametrize("seed", range(6))
def test_skipped_blocks_and_units_do_not_change_identity(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    base = Arch.sample(rng)
    # force something to be skipped: a shallow unit and fewer than 4 scales
    data = base.to_json()
    data["d"][0] = 2
    data["s"] = int(rng.choice([2, 3]))
    base = Arch.from_json(data)
    active = set(base.active_blocks())
    assert len(active) < 16

    other = base.to_json()
    for i in range(16):
        if i not in active:
            other["ks"][i] = int(rng.choice([k for k in KERNELS if k != other["ks"][i]]))
            other["e"][i] = int(rng.choice([w for w in EXPANDS if w != other["e"][i]]))
    for u in range(base.s, 4):
        other["d"][u] = int(rng.choice([d for d in DEPTHS if d != other["d"][u]]))
    twin = Arch.from_json(other)

    assert twin.to_json() != base.to_json()
    assert twin == base
    assert hash(twin) == hash(base)
    assert twin.id == base.id
    assert len({twin, base}) == 1
    assert twin.canonical().to_json() == base.canonical().to_json()
    assert twin.summary() == base.summary()
    assert twin.active_blocks() == base.active_blocks()


@pytest.mark.parametrize("arch", PRESETS + SAMPLED, ids=_arch_ids(PRESETS + SAMPLED))
def test_canonical_is_idempotent_and_keeps_active_choices(arch: Arch) -> None:
    canon = arch.canonical()
    assert isinstance(canon, Arch)
    assert canon.canonical().to_json() == canon.to_json()
    assert canon == arch and canon.id == arch.id
    assert canon.s == arch.s
    assert canon.d[: arch.s] == arch.d[: arch.s]
    for i in arch.active_blocks():
        assert canon.ks[i] == arch.ks[i]
        assert canon.e[i] == arch.e[i]


@pytest.mark.parametrize("seed", range(6))
def test_changing_an_active_choice_changes_identity(seed: int) -> None:
    rng = np.random.default_rng(2000 + seed)
    base = Arch.sample(rng)
    active = base.active_blocks()
    i = int(rng.choice(active))
    variants = []
    data = base.to_json()
    data["ks"][i] = int(rng.choice([k for k in KERNELS if k != data["ks"][i]]))
    variants.append(data)
    data = base.to_json()
    data["e"][i] = int(rng.choice([w for w in EXPANDS if w != data["e"][i]]))
    variants.append(data)
    data = base.to_json()
    u = int(rng.integers(base.s))
    data["d"][u] = int(rng.choice([d for d in DEPTHS if d != data["d"][u]]))
    variants.append(data)
    data = base.to_json()
    data["s"] = int(rng.choice([s for s in SCALES if s != data["s"]]))
    variants.append(data)
    for v in variants:
        other = Arch.from_json(v)
        assert other != base
        assert other.id != base.id


def test_id_format_and_stability() -> None:
    ids = {a.id for a in PRESETS + SAMPLED}
    for a in PRESETS + SAMPLED:
        assert re.fullmatch(r"[0-9a-f]{16}", a.id), a.id
        assert a.id == Arch.from_json(json.dumps(a.to_json())).id
    assert len(ids) == len(set(PRESETS + SAMPLED))
    # pinned: ids are stored on disk (latency tables, search results) and must not drift between versions
    assert Arch.preset("L").id == "87135493114e480e"
    assert Arch.preset("M").id == "e9f48bc953a54270"
    assert Arch.preset("S").id == "97204a45a6f7b5a6"


def test_equality_with_other_types() -> None:
    arch = Arch.preset("S")
    assert arch != arch.to_json()
    assert arch != "S"
    assert (arch == 3) is False


# ------------------------------------------------------------- sampling ---------------------------------------------


def test_sample_is_deterministic_for_a_seed() -> None:
    a = [Arch.sample(np.random.default_rng(123)) for _ in range(3)]
    assert a[0].to_json() == a[1].to_json() == a[2].to_json()
    r1, r2 = np.random.default_rng(7), np.random.default_rng(7)
    seq1 = [Arch.sample(r1).to_json() for _ in range(20)]
    seq2 = [Arch.sample(r2).to_json() for _ in range(20)]
    assert seq1 == seq2
    # and consecutive draws differ
    assert len({json.dumps(x) for x in seq1}) > 15


def test_different_seeds_give_different_archs() -> None:
    drawn = {Arch.sample(np.random.default_rng(seed)).id for seed in range(30)}
    assert len(drawn) > 25


def test_sampling_covers_every_choice() -> None:
    rng = np.random.default_rng(0)
    draws = [Arch.sample(rng) for _ in range(400)]
    for i in range(16):
        assert {a.ks[i] for a in draws} == set(KERNELS), i
        assert {a.e[i] for a in draws} == set(EXPANDS), i
    for u in range(4):
        assert {a.d[u] for a in draws} == set(DEPTHS), u
    assert {a.s for a in draws} == set(SCALES)
    # and roughly uniformly: each s value about a third of the time
    counts = np.bincount([a.s for a in draws], minlength=5)[2:]
    assert counts.min() > 400 / 3 * 0.6


@pytest.mark.parametrize("rng", [0, None, np.random.RandomState(0), "seed", 1.5])
def test_sample_rejects_non_generator(rng: object) -> None:
    with pytest.raises(ValueError, match="Generator"):
        Arch.sample(rng)  # type: ignore[arg-type]


# -------------------------------------------------------------- summary ---------------------------------------------

SUMMARY_RE = re.compile(r"K\[(\d(?:,\d)*)\] W\[(\d(?:,\d)*)\] D\[(\d(?:,\d)*)\] S([234])(?: R([01]))?")


def test_summary_of_largest() -> None:
    assert Arch.largest().summary() == f"K[{','.join(['7'] * 16)}] W[{','.join(['8'] * 16)}] D[4,4,4,4] S4"
    assert Arch.preset("S").summary() == "K[3,3,3,3] W[2,2,2,2] D[2,2] S2"


@pytest.mark.parametrize("arch", PRESETS + SAMPLED, ids=_arch_ids(PRESETS + SAMPLED))
def test_summary_format(arch: Arch) -> None:
    m = SUMMARY_RE.fullmatch(arch.summary())
    assert m, arch.summary()
    ks = [int(x) for x in m.group(1).split(",")]
    es = [int(x) for x in m.group(2).split(",")]
    ds = [int(x) for x in m.group(3).split(",")]
    active = arch.active_blocks()
    assert ks == [arch.ks[i] for i in active]
    assert es == [arch.e[i] for i in active]
    assert ds == list(arch.d[: arch.s])
    assert int(m.group(4)) == arch.s
    assert int(m.group(5) or 2) == arch.r
