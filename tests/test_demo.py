"""`evcollide demo` with the default profile finds the scene's objects (its regime: a hovering
camera), window by window against the ground truth."""

import json

from evcollide.host.cli import main


def test_demo_default_profile_finds_every_object(capsys, tmp_path):
    js = tmp_path / "demo.json"
    rc = main(["demo", "--profile", "default", "--quiet", "--json", str(js)])
    out = capsys.readouterr().out
    assert rc == 0, out
    last = out.splitlines()[-1]
    assert "24/24 object-windows found, 0 false alarm(s)" in last, last
    doc = json.loads(js.read_text())
    assert len(doc["windows"]) == 12, len(doc["windows"])
    for w in doc["windows"]:
        assert len(w["ground_truth"]) == 2, (w["index"], w["ground_truth"])
