"""The `default` profile's hardware (50 ms windows warped to their centre with RK4, close_open)
exports and lints clean for every preset, with the waivers of tests/test_hdl_export.py."""

import pytest

from evcollide.golden.config import PRESETS, PipelineConfig
from evcollide.golden.params import profile

from test_hdl_export import export_and_lint


@pytest.mark.parametrize("preset", ["davis240", "davis346", "hd_bin4"])
def test_default_profile_exports_and_lints(preset, tmp_path):
    w, h, b = PRESETS[preset]
    cfg = PipelineConfig.from_params(profile("default", binning=b), (w, h))
    assert cfg.warp_order == 4 and cfg.warp_origin_us == cfg.window_us // 2, cfg
    assert cfg.morphology == "close_open"
    info, _ = export_and_lint(cfg, tmp_path)
    assert info["module"].startswith("evcollide_"), info["module"]
