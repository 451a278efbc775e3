"""Golden-image regression in Mitsuba's own style (its src/render/tests/test_renders.py): fixed seeds, small
images, a stored reference mean and per-pixel variance, a per-pixel Z-test with a Sidak multiple-test
correction and a pass threshold on the fraction of accepted pixel values; plus one Z-test of the image mean,
which catches the small global shifts (a few % brighter) that single pixels are too noisy to show.
Regenerate the reference with scripts/make_golden_render.py.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import stats

from datagen.core.encode import decode_npz
from tests.render.fixtures import GOLDEN_VIEWS, golden_renders

REFERENCE = Path(__file__).parent / "golden" / "anny_views.npz"
TEST_SEEDS = range(5000, 5008)  # disjoint from the reference's seeds
ALPHA = 0.01  # family-wise false-rejection rate per image (Sidak over all tested values)
MIN_ACCEPTED = 0.9975  # Mitsuba's pass threshold on the fraction of accepted values
MAX_MEAN_Z = 4.0


def z_scores(samples: list[np.ndarray], ref_mean: np.ndarray, ref_var: np.ndarray, n_ref: int, step: float):
    """Per-value Z of the test mean against the reference, with the reference's per-render variance.

    Outputs are discrete (8-bit RGB; alpha in steps of 1/spp), so the variance is floored at a quantisation
    step's (step^2 / 12): a pixel that never changed in the reference is not treated as exact.
    """
    stack = np.stack(samples).astype(np.float64)
    var = np.maximum(ref_var.astype(np.float64), step**2 / 12.0)
    se = np.sqrt(var * (1.0 / len(samples) + 1.0 / n_ref))
    return (stack.mean(axis=0) - ref_mean) / se, var


def accepted_values(z: np.ndarray, alpha: float = ALPHA) -> np.ndarray:
    level = 1.0 - (1.0 - alpha) ** (1.0 / z.size)
    return 2.0 * stats.norm.sf(np.abs(z)) > level


def mean_z(samples, ref_mean, var, n_ref) -> float:
    """Z of the whole image's mean (pixels' noise taken as independent)."""
    diff = np.stack(samples).astype(np.float64).mean() - ref_mean.mean()
    return float(diff / (np.sqrt(var.sum()) / var.size * np.sqrt(1.0 / len(samples) + 1.0 / n_ref)))


def write_diff(path: Path, test_mean, ref_mean, accepted) -> None:
    diff = np.clip(np.abs(test_mean - ref_mean) * 4.0, 0, 255).astype(np.uint8)
    diff[~accepted.all(axis=-1)] = (255, 0, 0)
    panels = np.concatenate([ref_mean.astype(np.uint8), test_mean.astype(np.uint8), diff], axis=1)
    Image.fromarray(np.kron(panels, np.ones((4, 4, 1), np.uint8))).save(path)


def check(ref, info, index, rgb_samples, alpha_samples, tmp_path=None) -> str | None:
    """None if the renders match the reference, else the reason (and a diff image in tmp_path)."""
    n_ref = info["samples"]
    z_rgb, var_rgb = z_scores(rgb_samples, ref[f"view{index}_rgb_mean"], ref[f"view{index}_rgb_var"], n_ref, 1.0)
    z_alpha, _ = z_scores(alpha_samples, ref[f"view{index}_alpha_mean"], ref[f"view{index}_alpha_var"], n_ref,
                          1.0 / info["render"]["spp"])
    accepted, accepted_alpha = accepted_values(z_rgb), accepted_values(z_alpha)
    z_mean = mean_z(rgb_samples, ref[f"view{index}_rgb_mean"], var_rgb, n_ref)
    if accepted.mean() >= MIN_ACCEPTED and accepted_alpha.mean() >= MIN_ACCEPTED and abs(z_mean) < MAX_MEAN_Z:
        return None
    reason = (f"view {index}: {accepted.mean():.3%} of RGB and {accepted_alpha.mean():.3%} of alpha values pass "
              f"(need {MIN_ACCEPTED:.2%}); image mean z = {z_mean:.1f} (limit {MAX_MEAN_Z})")
    if tmp_path is not None:
        out = Path(tmp_path) / f"golden_view{index}_diff.png"
        write_diff(out, np.stack(rgb_samples).astype(np.float64).mean(axis=0), ref[f"view{index}_rgb_mean"], accepted)
        reason += f"; reference | test | 4x difference (rejected in red): {out}"
    return reason


@pytest.fixture(scope="module")
def reference():
    data = decode_npz(REFERENCE.read_bytes())
    return data, json.loads(data["info"].item())


@pytest.fixture(scope="module")
def renders():
    return golden_renders(TEST_SEEDS)


@pytest.mark.parametrize("index", GOLDEN_VIEWS)
def test_golden_image(reference, renders, index, tmp_path):
    ref, info = reference
    views = renders[index]
    problem = check(ref, info, index, [v.rgb for v in views], [v.alpha for v in views], tmp_path)
    assert problem is None, problem + "  (if the change is intended: scripts/make_golden_render.py)"
    # The AOVs are one sample at each pixel centre, hence deterministic: compare them directly.
    view, mask = views[0], ref[f"view{index}_mask"]
    assert (view.mask != mask).mean() < 0.002
    both = view.mask & mask
    assert np.abs(view.aovs["depth"] - ref[f"view{index}_depth"])[both].max() < 1e-4
    assert np.abs(view.aovs["normal"] - ref[f"view{index}_normal"].astype(np.float32))[both].max() < 2e-3


def test_the_comparison_has_teeth(reference, renders):
    """A one-pixel shift fails the per-pixel test, 3% more light fails the image-mean test; unchanged passes."""
    ref, info = reference
    index = GOLDEN_VIEWS[0]
    rgb, alpha = [v.rgb for v in renders[index]], [v.alpha for v in renders[index]]
    assert check(ref, info, index, rgb, alpha) is None
    shifted = check(ref, info, index, [np.roll(x, 1, axis=1) for x in rgb], [np.roll(a, 1, axis=1) for a in alpha])
    assert shifted is not None and "of RGB" in shifted
    brighter = [np.clip(x.astype(np.float64) * 1.03, 0, 255) for x in rgb]
    assert check(ref, info, index, brighter, alpha) is not None
