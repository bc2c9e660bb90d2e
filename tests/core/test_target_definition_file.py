"""calibration_targets/definition_file.py and the two definition kinds that use it."""
from __future__ import annotations

import json
from dataclasses import dataclass

import pytest

from calibration_targets.definition_file import build_definition, find_definition, read_definition, save_definition
from calibration_targets.dot_matrix import DotMatrixTarget, find_dot_target
from calibration_targets.spec import TargetSpec, find_target
from core.errors import InputError


@dataclass(frozen=True)
class _Thing:
    n: int
    w_mm: float = 1.0

    def __post_init__(self):
        if self.n < 1:
            raise InputError("n must be at least 1.")


def _load_thing(path):
    return build_definition(_Thing, read_definition(path, "Thing definition"), str(path), {"n": int, "w_mm": float},
                            required=("n",))


def _raises_naming(path, fn, *words):
    with pytest.raises(InputError) as e:
        fn(path)
    msg = str(e.value)
    assert str(path) in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


@pytest.mark.parametrize("load, kind", [(_load_thing, None), (TargetSpec.load, "chessboard"),
                                        (DotMatrixTarget.load, "dot_matrix")])
def test_bad_json_missing_file_and_wrong_schema_name_the_file(tmp_path, load, kind):
    _raises_naming(tmp_path / "absent.json", load, "does not exist")
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema_version": 1, "kind": ', encoding="utf-8")
    _raises_naming(bad, load, "cannot be read as JSON")
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00")
    _raises_naming(binary, load, "cannot be read as JSON")
    newer = tmp_path / "newer.json"
    newer.write_text(json.dumps({"schema_version": 2, "kind": kind, "n": 3, "cols": 9, "rows": 6, "square_mm": 20}),
                     encoding="utf-8")
    _raises_naming(newer, load, "schema_version 2 is not supported", "reads 1")


def test_helper_checks_fields_numbers_and_validation(tmp_path):
    p = tmp_path / "t.json"
    for obj, words in (({"n": 2, "colour": 1}, ("unknown field(s) colour", "Known: n, w_mm")),
                       ({"w_mm": 2}, ("missing field(s) n",)),
                       ({"n": "two"}, ("a number field is not a number",)),
                       ({"n": 0}, ("n must be at least 1",))):
        p.write_text(json.dumps(obj), encoding="utf-8")
        _raises_naming(p, _load_thing, *words)
    p.write_text(json.dumps({"schema_version": 1, "n": "3", "w_mm": 2}), encoding="utf-8")
    t = _load_thing(p)
    assert t == _Thing(3, 2.0) and isinstance(t.w_mm, float)


def test_save_is_atomic_and_round_trips(tmp_path):
    spec = TargetSpec(kind="charuco", cols=9, rows=6, square_mm=20, marker_mm=14, margin_mm=15, name="b")
    p = spec.save(tmp_path / "board.json")
    assert TargetSpec.load(p) == spec and json.loads(p.read_text())["schema_version"] == 1
    dots = DotMatrixTarget(pitch_mm=2.0, dot_diameter_mm=0.8, a_min=-3, a_max=4, b_min=-2, b_max=5, name="d")
    assert DotMatrixTarget.load(dots.save(tmp_path / "dots.json")) == dots
    before = p.read_bytes()
    with pytest.raises(TypeError):
        save_definition(p, {"schema_version": 1, "bad": object()})   # not serialisable
    assert p.read_bytes() == before                                    # the existing file is untouched
    assert not list(tmp_path.glob(".*.tmp"))


def test_find_by_standard_name_or_path(tmp_path):
    std = {"a": _Thing(1), "b": _Thing(2)}
    p = tmp_path / "mine.json"
    p.write_text('{"n": 5}', encoding="utf-8")
    assert find_definition("b", _load_thing, lambda: std, "thing") == _Thing(2)
    assert find_definition(str(p), _load_thing, lambda: std, "thing") == _Thing(5)
    with pytest.raises(InputError, match=r"No thing 'c'\. Give a \.json file or one of: a, b\."):
        find_definition("c", _load_thing, lambda: std, "thing")
    with pytest.raises(InputError, match=r"No target definition 'nope'\. Give a \.json file or one of: .*charuco_9x6_20mm"):
        find_target("nope")
    with pytest.raises(InputError, match=r"No dot-matrix target 'nope'\. Give a \.json file or one of: dot_matrix_1mm"):
        find_dot_target("nope")
    assert find_target("charuco_9x6_20mm").name == "charuco_9x6_20mm" and find_dot_target(None).pitch_mm == 1.0
