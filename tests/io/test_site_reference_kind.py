"""The reference entry's ``kind`` (lidar, gnss, radar) and its optional noise figures."""

from __future__ import annotations

from pathlib import Path

import pytest
from io_checks import assert_names_place as _check

from roadsync.errors import InputError
from roadsync.io.site import load_site

SITE = """\
reference:
  - id: ref-1
    tracks: ref-1.csv
{extra}cameras:
  - id: cam-1
    lat: 30.2741
    lon: 120.1551
    width: 1920
    height: 1080
    tracks: cam-1.csv
"""


def _site(tmp_path: Path, extra: str) -> Path:
    p = tmp_path / "site.yaml"
    p.write_text(SITE.format(extra=extra), encoding="utf-8")
    return p


def test_kind_defaults_to_lidar(tmp_path: Path) -> None:
    ref = load_site(_site(tmp_path, "")).reference[0]
    assert (ref.kind, ref.sigma_m, ref.bias_tau_s) == ("lidar", None, None)


@pytest.mark.parametrize("kind", ["lidar", "gnss", "radar"])
def test_every_kind_of_the_contract(tmp_path: Path, kind: str) -> None:
    assert load_site(_site(tmp_path, f"    kind: {kind}\n")).reference[0].kind == kind


def test_noise_figures(tmp_path: Path) -> None:
    extra = "    kind: gnss\n    sigma_m: 2.5\n    bias_tau_s: 45\n"
    ref = load_site(_site(tmp_path, extra)).reference[0]
    assert (ref.kind, ref.sigma_m, ref.bias_tau_s) == ("gnss", 2.5, 45.0)


@pytest.mark.parametrize(
    ("extra", "column", "match"),
    [
        ("    kind: gps\n", "reference[0].kind", "'lidar', 'gnss' or 'radar'"),
        ("    kind: 3\n", "reference[0].kind", "'lidar', 'gnss' or 'radar'"),
        ("    kind: gnss\n    sigma_m: 0\n", "reference[0].sigma_m", "greater than 0"),
        ("    kind: gnss\n    sigma_m: -1\n", "reference[0].sigma_m", "greater than 0"),
        ("    bias_tau_s: 0\n", "reference[0].bias_tau_s", "greater than 0"),
    ],
)
def test_bad_kind_or_noise_refused_by_place(
    tmp_path: Path, extra: str, column: str, match: str
) -> None:
    p = _site(tmp_path, extra)
    with pytest.raises(InputError, match=match) as exc:
        load_site(p)
    key = column.rsplit(".", 1)[1]
    row = 1 + next(k for k, line in enumerate(p.read_text().splitlines()) if f"{key}:" in line)
    _check(exc, p, row, column)
