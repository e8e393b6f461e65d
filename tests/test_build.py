"""``evcollide build``: the build plan (dry run), the report parser, and (marked ``board``) a
real davis240 bitstream whose nextpnr report must show the pipeline clock at >= 100 MHz
within the part's EBR.

The full build takes minutes of one core (docs/board.md, 'Build figures'): it runs when
selected with ``-m board`` (or ``EVCOLLIDE_BOARD_BUILD=1``) and is skipped otherwise.
"""

import argparse
import json

import pytest

from evcollide.host.build import (BUILD_PRESETS, board_config, configure_parser, parse_report,
                                  run_build)
from evcollide.host.errors import InputError


def _args(*argv):
    ap = argparse.ArgumentParser()
    configure_parser(ap)
    return ap.parse_args(list(argv))


def test_dry_run_writes_the_plan(tmp_path, capsys):
    out = tmp_path / "plan"
    rep_path = tmp_path / "plan.json"
    assert run_build(_args("--preset", "davis240", "--dry-run", "--build-dir", str(out),
                           "--json", str(rep_path))) == 0
    name = "evcollide_davis240"
    for ext in (".il", ".lpf", ".ys"):
        assert (out / f"{name}{ext}").is_file(), f"{name}{ext} missing from the plan"
    lpf = (out / f"{name}.lpf").read_text()
    # the sensor word clock on the PCLKT0_0 ball, the data bits, the UART, the clocks
    for line in ('LOCATE COMP "evt3_sensor_0__clk__io" SITE "B11";',
                 'LOCATE COMP "evt3_sensor_0__data__io[15]" SITE "A5";',
                 'LOCATE COMP "uart_0__tx__io" SITE "L4";',
                 'FREQUENCY PORT "clk25_0__io" 25000000.0 HZ;',
                 'FREQUENCY PORT "evt3_sensor_0__clk__io" 50000000.0 HZ;'):
        assert line in lpf, f"{line} not in the LPF"
    script = (out / f"build_{name}.sh").read_text()
    assert '"$NEXTPNR_ECP5"' in script and f"--report {name}.report.json" in script
    assert "--85k --package CABGA381" in script
    rep = json.loads(rep_path.read_text())
    assert rep["dry_run"] and rep["bitstream"] is None and rep["uart_divisor"] == 33
    assert f"{name}.il" in rep["files"]
    assert "plan written" in capsys.readouterr().out
    il = (out / f"{name}.il").read_text()
    assert "EHXPLLL" in il and "CLKFB_DIV" in il
    # the committed pin map is the one the build writes
    from pathlib import Path
    repo = Path(__file__).resolve().parents[1]
    committed = [ln for ln in (repo / "constraints" / "ulx3s_85f.lpf").read_text().splitlines()
                 if ln.strip() and not ln.startswith("#")]
    generated = [ln for ln in lpf.splitlines() if ln.strip() and not ln.startswith("#")]
    assert committed == generated, "constraints/ulx3s_85f.lpf differs from the build's LPF"


def test_wiring_table_is_current():
    import csv
    from pathlib import Path
    from evcollide.hdl.board.ulx3s import wiring_table
    repo = Path(__file__).resolve().parents[1]
    with open(repo / "constraints" / "ulx3s_sensor.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows == wiring_table(), "constraints/ulx3s_sensor.csv differs from SENSOR_PINS"
    assert rows[0]["ball"] == "B11" and len(rows) == 18


def test_bad_options():
    with pytest.raises(InputError, match="option --preset: must be one of davis240, davis346, "
                                         "hd_bin4 .the presets that fit the LFE5U-85F., "
                                         "not 'hd'"):
        run_build(_args("--preset", "hd", "--dry-run"))
    with pytest.raises(InputError, match="option --board: must be one of ulx3s-85f, not 'x'"):
        run_build(_args("--board", "x", "--dry-run", "--build-dir", "/tmp/never"))
    with pytest.raises(InputError, match="option --profile: must be one of"):
        run_build(_args("--profile", "nope", "--dry-run"))
    assert BUILD_PRESETS == ("davis240", "davis346", "hd_bin4")


def test_board_config_matches_host():
    from evcollide.golden.params import profile
    from evcollide.golden.types import Camera
    p = profile("default")
    assert board_config("davis240", p).name == "davis240"
    assert board_config("hd_bin4", p).binning == 4
    with pytest.raises(InputError, match="option --preset: davis240 is 240x180, the camera "
                                         "346x260"):
        board_config("davis240", p, Camera(346, 260))
    cam = Camera(240, 180).with_intrinsics(200.0, 200.0, 120.5, 90.0)
    cfg = board_config(None, p, cam)
    assert cfg.cx_fx == round(120.5 * (1 << cfg.warp.coord_frac))


def test_parse_report(tmp_path):
    rep = {"fmax": {"$glbnet$clk": {"achieved": 101.5, "constraint": 100.0},
                    "$glbnet$core.word_clk": {"achieved": 140.2, "constraint": 50.0}},
           "utilization": {"TRELLIS_COMB": {"used": 12000, "available": 83640},
                           "DP16KD": {"used": 97, "available": 208}},
           "critical_paths": [{"from": "$glbnet$clk", "to": "$glbnet$clk", "path": [
               {"type": "clk-to-q", "from": {"cell": "a"}, "to": {"cell": "a"}, "delay": 0.5},
               {"type": "routing", "from": {"cell": "a"}, "to": {"cell": "b"}, "delay": 1.0},
               {"type": "setup", "from": {"cell": "b"}, "to": {"cell": "b"}, "delay": 0.1}]}]}
    p = tmp_path / "r.json"
    p.write_text(json.dumps(rep))
    out = parse_report(p, None, {"sync": 100.0, "word": 50.0})
    assert out["fmax_mhz"] == {"sync": 101.5, "word": 140.2}
    assert out["target_mhz"] == {"sync": 100.0, "word": 50.0}
    assert out["resources"]["LUT4"] == [12000, 83640]
    assert out["resources"]["DP16KD"] == [97, 208]
    assert out["critical_paths"]["sync"][0].startswith("a -> a (clk-to-q")
    # the log form of older nextpnr
    log = tmp_path / "x.tim"
    log.write_text("Info: Max frequency for clock '$glbnet$clk': 57.09 MHz (FAIL at 100.00 MHz)\n"
                   "Info: \t          TRELLIS_IO:      31/    365     8%\n")
    out = parse_report(None, log, {"sync": 100.0})
    assert out["fmax_mhz"] == {"sync": 57.09} and out["resources"]["TRELLIS_IO"] == [31, 365]


@pytest.mark.board
def test_build_davis240_bitstream(tmp_path, request):
    """The CI build: davis240 on the ULX3S-85F, pipeline clock >= 100 MHz, EBR within the
    part. Minutes of one core (docs/board.md): it runs when selected (``-m board``) or with
    ``EVCOLLIDE_BOARD_BUILD=1``, and is skipped otherwise."""
    import os
    if "board" not in (request.config.option.markexpr or "") and \
            os.environ.get("EVCOLLIDE_BOARD_BUILD") != "1":
        pytest.skip("the bitstream build takes minutes: select it with -m board or "
                    "EVCOLLIDE_BOARD_BUILD=1")
    rep_path = tmp_path / "davis240.json"
    assert run_build(_args("--preset", "davis240", "--build-dir", str(tmp_path / "b"),
                           "--json", str(rep_path))) == 0
    rep = json.loads(rep_path.read_text())
    assert rep["bitstream"] and (tmp_path / "b" / "evcollide_davis240.bit").stat().st_size > 0
    used, avail = rep["resources"]["DP16KD"]
    assert used <= avail == 208, f"DP16KD {used} of {avail}"
    assert rep["target_mhz"]["sync"] == 100.0
    assert rep["fmax_mhz"]["sync"] >= 100.0, (
        f"pipeline clock {rep['fmax_mhz']['sync']} MHz < 100 MHz; critical path: "
        f"{rep.get('critical_paths', {}).get('sync', [])[:12]}")
    assert rep["fmax_mhz"]["word"] >= 50.0


def test_support_option_builds_another_filter(tmp_path):
    # --support K elaborates the support filter with k = K (a bitstream for a noisy sensor);
    # the plan's netlist differs from the profile's k = 1 only there
    ils = {}
    for k in (None, 2):
        out = tmp_path / f"k{k}"
        argv = ["--preset", "davis240", "--dry-run", "--build-dir", str(out)]
        assert run_build(_args(*argv, *(["--support", str(k)] if k else []))) == 0
        ils[k] = [ln for ln in (out / "evcollide_davis240.il").read_text().splitlines()
                  if "attribute \\src" not in ln]
    assert ils[None] != ils[2]
    with pytest.raises(InputError, match="option --support: must be in 0..4, not 5"):
        run_build(_args("--support", "5", "--dry-run", "--build-dir", str(tmp_path / "x")))


def test_binning_option_builds_a_binned_pipeline(tmp_path):
    # --binning 2 on davis240: a 120 x 90 accumulator (fewer EBR), the plan elaborates
    from evcollide.golden.params import profile
    out = tmp_path / "b2"
    assert run_build(_args("--preset", "davis240", "--binning", "2", "--dry-run", "--build-dir",
                           str(out))) == 0
    p = profile("default")
    assert board_config("davis240", p, binning=2).binning == 2
    assert board_config("davis240", p).binning == 1
    assert board_config("davis240", p, binning=2).memory()["ebr_total"] < \
        board_config("davis240", p).memory()["ebr_total"]
    with pytest.raises(InputError, match="option --binning: must be 1, 2, 4 or 8, not 3"):
        board_config("davis240", p, binning=3)
