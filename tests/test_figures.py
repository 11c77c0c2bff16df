"""``python -m analysis figures``: a reduced run (24² slices, 61² tables, B up to L = 7) and its checks."""
from __future__ import annotations

import csv
import math
import re

import numpy as np
import pytest

from analysis import cli, figures
from analysis.figures_page import claim_two_tables

FIELD_KEYS = [f.key for f in figures.FIELDS]
REDUCED = ["--resolution", "61", "--slice-size", "24", "--image-size", "24", "--pairs", "64", "--max-L", "4",
           "--taylor-max-L", "7", "--check-slice-size", "16", "--quiet"]


@pytest.fixture(scope="module")
def run(tmp_path_factory, sunbeam_path):
    out = tmp_path_factory.mktemp("figures")
    assert cli.main(["figures", "--out", str(out), "--data-dir", str(sunbeam_path.parent)] + REDUCED) == 0
    rows = list(csv.DictReader(open(out / "figures.csv")))
    fields = {r["field"]: r for r in csv.DictReader(open(out / "fields.csv"))}
    fig5 = {r["panel"]: r for r in csv.DictReader(open(out / "figure5.csv"))}
    return out, rows, fields, fig5


def _by(rows, field, method, variant=""):
    return {int(r["L"]): r for r in rows if r["field"] == field and r["method"] == method and r["variant"] == variant}


def test_csv_rows_and_finite_numbers(run):
    _, rows, fields, fig5 = run
    assert list(fields) == FIELD_KEYS
    for key in FIELD_KEYS:
        assert sorted(_by(rows, key, "chebyshev")) == [1, 2, 3, 4]
        assert sorted(_by(rows, key, "taylor")) == [3, 5, 7]
        assert sorted(_by(rows, key, "taylor", "w0_w1_of_L3")) == [2]
    for r in rows:
        for col in ("slice_err_p95", "slice_err_mean", "slice_werr_p95", "pairs_err_p95", "slice_de2000_p95",
                    "slice_de2000_exposed_p95", "slice_de2000_exposed_mean", "offspec_Y_ratio", "asymmetry"):
            assert math.isfinite(float(r[col])), (r["field"], r["method"], r["L"], col)
    for s in fields.values():
        for col in ("gain_ru", "exposed_gain_ru", "max_phase_rad", "born_err_max", "seconds"):
            assert math.isfinite(float(s[col])), col
        assert float(s["gain_ru"]) == pytest.approx(float(s["paper_gain_ru"]) / 42.25)
    assert set(fig5) == {"BR", "M_L2", "B_2tables", "B_L3"}
    assert all(math.isfinite(float(v)) for r in fig5.values() for k, v in r.items() if k.endswith("_ratio"))


def test_method_M_errors_fall_with_L(run):
    _, rows, _, _ = run
    for key in FIELD_KEYS:
        M = _by(rows, key, "chebyshev")
        total = [float(M[L]["slice_err_p95"]) for L in (1, 2, 3, 4)]
        w_only = [float(M[L]["slice_werr_p95"]) for L in (1, 2, 3, 4)]
        assert total[1] < total[0], key
        assert w_only[3] < w_only[0], key
        if w_only[0] > 0.02:  # not already at the noise of a 24² slice
            assert w_only[0] > w_only[1] > w_only[2] > w_only[3], (key, w_only)


def test_independent_checks(run):
    """M's series at L = 4 against BR; B at L = 3 is first-order Born; the patch-size factor."""
    out, rows, fields, fig5 = run
    for key in FIELD_KEYS:
        assert float(_by(rows, key, "chebyshev")[4]["slice_werr_p95"]) < 0.02, key
        # B L = 3 against BR of the field scaled by ε, over ε²: the same function off the mirror lobe.
        assert float(fields[key]["born_err_max"]) < 1e-3, key
        b3 = _by(rows, key, "taylor")[3]
        assert float(b3["asymmetry"]) < 1e-3, key          # first-order Born is point-symmetric
        b2 = _by(rows, key, "taylor", "w0_w1_of_L3")[2]
        assert float(b2["offspec_Y_ratio"]) < 1e-3, key    # two Taylor tables: the mirror lobe only
    assert float(fig5["M_L2"]["order1_Y_ratio"]) == pytest.approx(1.0, abs=0.15)
    assert float(fig5["B_2tables"]["offspec_Y_ratio"]) < 1e-3
    text = (out / "figures.md").read_text(encoding="utf-8")
    measured = float(re.search(r"ratio \*\*([0-9.]+)\*\*, predicted 4.00", text).group(1))
    assert measured == pytest.approx(4.0, rel=0.2)


def test_page_has_every_figure_and_claim(run):
    out, _, _, _ = run
    text = (out / "figures.md").read_text(encoding="utf-8")
    for spec in figures.FIELDS:
        assert f"### {spec.title}" in text
    assert "42.25×" in text and "94.7 RU" in text and "473 RU" in text and "23.7 RU" in text
    claims = re.findall(r"^\d\. \*\*(.+?)\*\*: \*(confirmed|partly|not confirmed)\*\.$", text, flags=re.M)
    assert len(claims) == 5, claims
    for name in re.findall(r"!\[\]\(([^)]+\.png)\)", text):
        assert (out / name).stat().st_size > 50, name
    assert (out / "figure5_M_L2_exposed.png").exists() and (out / "sunbeam_B_L3_paper.png").exists()


def test_patch_factor_and_symmetry_helpers():
    assert figures.patch_factor(10.0) == pytest.approx(42.25)
    assert figures.project_gain(4000.0, 10.0) == pytest.approx(94.6746, rel=1e-5)
    size = 16
    inside = np.ones((size, size), dtype=bool)
    c = (np.arange(size) + 0.5) / size * 2 - 1
    x, y = np.meshgrid(c, c[::-1])
    symmetric = np.stack([np.zeros_like(x), x * x + y * y, np.zeros_like(x)], -1)
    assert figures.asymmetry(inside, symmetric[inside]) == pytest.approx(0.0, abs=1e-12)
    one_sided = symmetric * (x > 0)[..., None]
    assert figures.asymmetry(inside, one_sided[inside]) == pytest.approx(1.0)
    brighter_above = symmetric * np.where(y > 0, 2.0, 1.0)[..., None]
    assert figures.upper_lower_ratio(inside, brighter_above[inside]) == pytest.approx(2.0)


def test_verdicts_follow_the_numbers():
    """The page's verdicts are computed: a field whose L = 2 misses 2 % makes claim 1 'partly'."""
    fake = {"summary": {"title": "F", "M_L_for_2%": 3, "M_L_for_1%": 4},
            "M": {2: {"slice_err_p95": 0.03, "slice_err_mean": 0.01, "slice_de2000_exposed_p95": 3.0,
                      "slice_de2000_p95": 4.0}}}
    good = {"summary": {"title": "G", "M_L_for_2%": 2, "M_L_for_1%": 2},
            "M": {2: {"slice_err_p95": 0.005, "slice_err_mean": 0.001, "slice_de2000_exposed_p95": 1.0,
                      "slice_de2000_p95": 1.0}}}
    assert claim_two_tables([good, good])[0] == "confirmed"
    assert claim_two_tables([good, fake])[0] == "partly"
    assert claim_two_tables([fake])[0] == "not confirmed"


def test_unknown_field_is_refused(tmp_path):
    assert cli.main(["figures", "--out", str(tmp_path / "o"), "--fields", "nothing", "--quiet"]) == 2
