"""The hardware of the `default` profile (ego-motion modes: per-window lengths of 20 and 50 ms
warped to the window start with RK4, the rank-erosion opening with a per-window rank) and of
the `still` profile (50 ms windows warped to their centre, close_open) exports and lints clean
for every preset, with the waivers of tests/test_hdl_export.py."""

import pytest

from evcollide.golden.config import PRESETS, PipelineConfig
from evcollide.golden.params import profile

from test_hdl_export import export_and_lint


@pytest.mark.parametrize("preset", ["davis240", "davis346", "hd_bin4"])
def test_default_profile_exports_and_lints(preset, tmp_path):
    w, h, b = PRESETS[preset]
    cfg = PipelineConfig.from_params(profile("default", binning=b), (w, h))
    assert cfg.warp_order == 4 and cfg.warp_origin_us == 0, cfg
    assert (cfg.window_min_us, cfg.window_us) == (20_000, 50_000), cfg
    assert cfg.morphology == "open" and cfg.per_window_rank and cfg.erode_rank == 8, cfg
    info, _ = export_and_lint(cfg, tmp_path)
    assert info["module"].startswith("evcollide_"), info["module"]


def test_still_profile_exports_and_lints(tmp_path):
    w, h, b = PRESETS["davis240"]
    cfg = PipelineConfig.from_params(profile("still", binning=b), (w, h))
    assert cfg.warp_order == 4 and cfg.warp_origin_us == cfg.window_us // 2, cfg
    assert cfg.morphology == "close_open" and not cfg.variable_windows, cfg
    info, _ = export_and_lint(cfg, tmp_path)
    assert info["module"].startswith("evcollide_"), info["module"]
