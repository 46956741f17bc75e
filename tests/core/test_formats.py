"""The shared JSON encoder and TOML reader."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from trajcheck.core.errors import TomlFileError
from trajcheck.core.jsonio import to_json
from trajcheck.core.toml import check_keys, parse_toml, read_named_toml


def test_json_numpy_and_paths_as_plain_values() -> None:
    doc = {"n": np.int64(3), "x": np.float32(0.5), "v": np.arange(3), "p": Path("a/b")}
    expected = {"n": 3, "p": "a/b", "v": [0, 1, 2], "x": 0.5}
    assert json.loads(to_json(doc, sort_keys=True)) == expected


def test_json_refuses_what_nobody_meant_to_write() -> None:
    with pytest.raises(TypeError, match="not JSON-serialisable: object"):
        to_json({"x": object()})
    with pytest.raises(ValueError, match="Out of range float"):
        to_json({"x": math.nan}, allow_nan=False)


def test_unknown_key_names_the_table_and_the_known_keys() -> None:
    table = parse_toml('name = "a"\nstpes = 3\n', "my.toml", TomlFileError)
    with pytest.raises(TomlFileError, match=r"my.toml: unknown key 'stpes' \(known: name, steps\)"):
        check_keys(table, ("name", "steps"), "my.toml", TomlFileError)
    check_keys({"name": "a"}, ("name", "steps"), "my.toml", TomlFileError)


def test_not_toml_names_the_source() -> None:
    with pytest.raises(TomlFileError, match=r"^bad.toml: not valid TOML"):
        parse_toml("name = ", "bad.toml", TomlFileError)


def test_named_file_by_path_or_shipped_name(tmp_path: Path) -> None:
    (tmp_path / "walk.toml").write_text("x = 1\n")
    path, text = read_named_toml("walk", tmp_path, "scenario", TomlFileError)
    assert (path, text) == (tmp_path / "walk.toml", "x = 1\n")
    with pytest.raises(TomlFileError, match=r"scenario 'run': no such file .* \(shipped: walk\)"):
        read_named_toml("run", tmp_path, "scenario", TomlFileError)


def test_a_folder_of_the_same_name_does_not_hide_the_shipped_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # `trajcheck run nightly` after the job made its output folder nightly/ in the work folder.
    (tmp_path / "walk.toml").write_text("x = 1\n")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "walk").mkdir()
    assert read_named_toml("walk", tmp_path, "scenario", TomlFileError)[0] == tmp_path / "walk.toml"
