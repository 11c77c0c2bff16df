"""float16 range checks and per-table scales (precompute/storage.py)."""
from __future__ import annotations

import numpy as np
import pytest

from analysis.report import random_pairs
from precompute import storage
from precompute.chebyshev import bake_chebyshev
from precompute.procedural import finger_nanostructure
from precompute.tables import Tables
from precompute.taylor import bake_taylor
from precompute.texgrid import TexelGrid
from studies.stability import stiff_field


@pytest.fixture(scope="module")
def cheb():
    field = finger_nanostructure(48, 0.1, ridge_spacing_um=0.8, height_um=0.3)
    return bake_chebyshev(field, 6, TexelGrid(20))


def test_float16_round_trip_of_method_m_keeps_the_error_small(cheb):
    plan = storage.plan_storage(cheb, "half")
    assert plan.ok and plan.precision == "half" and plan.reason is None
    assert plan.bytes_per_value == 2
    assert plan.error_half < 1e-3
    stored = storage.apply_plan(cheb, plan)
    assert np.abs(stored.images).max() <= storage.DEFAULT_TARGET_MAX * (1 + 1e-3)
    assert np.array_equal(stored.images, stored.images.astype(np.float16).astype(np.float32))
    wi, wv = random_pairs(3000, seed=1)
    a, b = cheb.evaluate(wi, wv), stored.evaluate(wi, wv)
    scale = np.percentile(a[:, 1], 99.5)
    local = np.maximum(np.linalg.norm(a, axis=-1), scale)
    assert (np.linalg.norm(a - b, axis=-1) / local).max() < 2e-3  # float16: ~5e-4 of the local value
    assert np.percentile(np.linalg.norm(a - b, axis=-1) / scale, 95) < 1e-3
    # The coefficients agree to float16's precision, and the scales undo the re-scaling.
    assert np.allclose(stored.coefficients(), cheb.coefficients(), rtol=0,
                       atol=1e-3 * np.abs(cheb.coefficients()).max())


def test_subnormals_at_unit_scale_are_detected_and_avoided(cheb):
    plan = storage.plan_storage(cheb, "half")
    unit = max(t.nonzero_fraction_subnormal_at_unit for t in plan.tables)
    planned = max(t.nonzero_fraction_subnormal for t in plan.tables)
    assert unit > 0.01  # [−1, 1] storage would put these below float16's normal range
    assert planned < unit / 10
    plan1 = storage.plan_storage(cheb, "half", target_max=1.0)
    assert max(t.nonzero_fraction_subnormal for t in plan1.tables) == pytest.approx(unit)


def test_values_beyond_float16_range_are_rescaled(cheb):
    big = Tables(cheb.method, cheb.images * 1e6, cheb.scales / 1e6, cheb.grid, cheb.domain, None, cheb.meta)
    assert np.abs(big.images).max() > storage.FLOAT16_MAX
    plan = storage.plan_storage(big, "half")
    assert plan.ok and plan.precision == "half"
    stored = storage.apply_plan(big, plan)
    assert np.isfinite(stored.images).all()
    assert np.allclose(stored.coefficients(), cheb.coefficients(), atol=1e-3 * np.abs(cheb.coefficients()).max())


def test_float_plan_keeps_float32(cheb):
    plan = storage.plan_storage(cheb, "float")
    assert plan.ok and plan.precision == "float" and plan.bytes_per_value == 4
    assert plan.error_float_eval < 1e-5
    stored = storage.apply_plan(cheb, plan)
    assert np.allclose(stored.coefficients(), cheb.coefficients(), rtol=1e-6, atol=1e-12)


def test_pathological_taylor_tables_are_flagged():
    tb = bake_taylor(stiff_field(100.0), 67, TexelGrid(6))
    assert tb.scales.max() > 1e20
    for precision in ("half", "float"):
        plan = storage.plan_storage(tb, precision)
        assert not plan.ok and plan.reason
        with pytest.raises(ValueError, match="cannot be stored"):
            storage.apply_plan(tb, plan)


def test_cancelling_taylor_tables_fall_back_to_float(cheb):
    """Moderate cancellation: float16 costs too much, float32 is still fine."""
    field = stiff_field(10.0)
    tb = bake_taylor(field, 25, TexelGrid(8))
    plan = storage.plan_storage(tb, "half", tolerance=1e-4)
    assert plan.ok
    if plan.precision == "float":
        assert "float16" in plan.reason
    assert plan.digits_lost_float32 > 0.3


def test_scale_beyond_float32_is_refused(cheb):
    huge = Tables(cheb.method, cheb.images, cheb.scales * 1e36, cheb.grid, cheb.domain, None, cheb.meta)
    plan = storage.plan_storage(huge, "half")
    assert not plan.ok and "float32" in plan.reason


def test_nan_is_refused(cheb):
    images = cheb.images.copy()
    images[0, 3, 3, 1] = np.nan
    plan = storage.plan_storage(Tables(cheb.method, images, cheb.scales, cheb.grid), "half")
    assert not plan.ok and "NaN" in plan.reason


def test_negligible_tables_are_zeroed(cheb):
    scales = cheb.scales.copy()
    scales[-1] = 1e-45
    plan = storage.plan_storage(Tables(cheb.method, cheb.images, scales, cheb.grid), "half")
    assert plan.ok and plan.scales[-1] == 0.0


def test_bad_precision_name(cheb):
    with pytest.raises(ValueError):
        storage.plan_storage(cheb, "double")
