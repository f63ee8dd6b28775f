"""The reproduction report: its numbers are the simulator's, its files are valid, it is self-contained and
deterministic, and a failed experiment makes it say so (and the command exit non-zero)."""

import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from html.parser import HTMLParser

import numpy as np
import pytest

import biotrack
from biotrack.report import SECTIONS, Content, ReportConfig, SectionBuilder, Simulation, Text, reproduce
from biotrack.report.document import VERDICTS

RUNS, SEED = 2, 3
THESIS_FIGURES = [f"fig-4.{i}" for i in range(1, 15)] + ["fig-5.1"]


@pytest.fixture(scope="module")
def cli_report(tmp_path_factory):
    """The real command on a small Monte Carlo size: ``biotrack reproduce --out DIR --runs 2 --seed 3``."""
    out = tmp_path_factory.mktemp("report")
    proc = subprocess.run([sys.executable, "-m", "biotrack", "reproduce", "--out", str(out), "--runs", str(RUNS),
                           "--seed", str(SEED), "--jobs", "2"], capture_output=True, text=True)
    return out, proc


def test_the_command_exits_0_and_writes_the_report(cli_report):
    out, proc = cli_report
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("report.md", "report.html", "metrics.csv", "metrics.json", "sweep.csv"):
        assert (out / name).stat().st_size > 0
    assert "verdict" in proc.stdout and "simulations ran" in proc.stdout
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["complete"] and doc["runs"] == RUNS and doc["seed"] == SEED
    assert {v["section"] for v in doc["verdicts"]} == {"table-4.1", "claim-1", "claim-2", "claim-3", "claim-4", "claim-5",
                                                          "future-1", "future-2", "physics",
                                                          "real-robot-loop", "real-robot-noise"}
    assert all(v["verdict"] in VERDICTS for v in doc["verdicts"])


def test_table_4_1_in_the_report_is_the_simulators(cli_report):
    out, _ = cli_report
    cells = json.loads((out / "metrics.json").read_text())["sections"]["table-4.1"]["cells"]
    md = (out / "report.md").read_text()
    assert len(cells) == 6
    for cell in cells:
        sc = biotrack.load_scenario(cell["path"], {"controller.type": cell["controller"]})
        assert cell["ours"] == biotrack.simulate(sc).metrics().per_run["peak_speed"][0]
        if cell["controller"] == "bioinspired":
            b2 = biotrack.load_scenario(cell["path"], {"controller.type": "bioinspired", "controller.B": 2.0})
            assert cell["ours_B2"] == biotrack.simulate(b2).metrics().per_run["peak_speed"][0]
        assert abs(cell["ours"] - cell["thesis"]) / cell["thesis"] < 0.01
        row = f"| {cell['controller']} | {cell['thesis']:.3f} | {cell['ours']:.3f} |"
        assert row in md


def test_claim_3_ratios_are_the_simulators(cli_report):
    out, _ = cli_report
    setting = json.loads((out / "metrics.json").read_text())["sections"]["claim-3"]["settings"][0]
    assert (setting["scenario"], setting["R"]) == ("line-noise", 1e-4)
    m = biotrack.simulate("line-noise", runs=RUNS, seed=SEED).metrics().per_run
    assert setting["position_ratio"]["mean"] == pytest.approx(np.mean(m["estimation_rmse"] / m["measurement_rmse"]), rel=1e-12)
    assert setting["position_ratio"]["mean"] < 1


def test_the_physics_section_is_the_simulators(cli_report):
    from biotrack.studies import physics as ph

    out, _ = cli_report
    section = json.loads((out / "metrics.json").read_text())["sections"]["physics"]
    cells = {(c["robot"], c["scenario"]): c for c in section["cells"]}
    assert len(cells) == len(ph.ROBOTS) * len(ph.SCENARIOS)
    thesis = ph.ROBOTS[0]
    cell = cells[("thesis", "circle-1.5")]
    runs = {p: biotrack.simulate(biotrack.load_scenario("circle-1.5", ph.overrides("circle-1.5", thesis, p, "backstepping")))
            for p in ("kinematic", "dynamic")}
    dynamic = cell["backstepping"]["plants"]["dynamic"]
    assert dynamic["loss"] == ph.loss_against_ideal(runs["dynamic"], runs["kinematic"])[0]
    assert dynamic["peak_torque"] == runs["dynamic"].metrics().per_run["peak_torque"][0] == 2.0  # at the motors' limit
    assert cell["backstepping"]["exceeds"] and not cell["bioinspired"]["exceeds"]
    for c in section["cells"]:  # no plant goes beyond its robot's limits
        for law in ph.CONTROLLERS:
            for plant, numbers in c[law]["plants"].items():
                if c["torque_max"] is not None and plant != "limited":
                    assert numbers["peak_torque"] <= c["torque_max"] + 1e-12
                if plant == "limited":
                    assert numbers["peak_wheel_speed"] <= c["wheel_speed_max"] + 1e-12
    assert "What the speed jump costs" in (out / "report.md").read_text()


def test_every_figure_named_in_the_report_exists_and_is_a_valid_image(cli_report):
    import matplotlib.image

    out, _ = cli_report
    md = (out / "report.md").read_text()
    named = sorted(set(re.findall(r"figures/([\w.\-]+\.(?:png|svg))", md)))
    for stem in THESIS_FIGURES:
        assert f"{stem}.png" in named and f"{stem}.svg" in named
    for name in named:
        path = out / "figures" / name
        if name.endswith(".png"):
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            height, width, _ = matplotlib.image.imread(path).shape
            assert width > 300 and height > 200
        else:
            assert ET.parse(path).getroot().tag == "{http://www.w3.org/2000/svg}svg"


class _References(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs, self.tags, self.images = [], [], 0

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.images += tag == "img"
        self.refs += [value for name, value in attrs if name in ("src", "href", "srcset", "data", "poster") and value]


def test_the_html_is_self_contained(cli_report):
    out, _ = cli_report
    text = (out / "report.html").read_text()
    parser = _References()
    parser.feed(text)
    assert "link" not in parser.tags and "script" not in parser.tags and "iframe" not in parser.tags
    assert all(ref.startswith(("data:", "#")) for ref in parser.refs), [r[:60] for r in parser.refs if not r.startswith("data:")]
    assert not re.search(r"url\(|@import|https?://", re.sub(r'src="data:[^"]*"', "", text))
    assert parser.images == len(list((out / "figures").glob("*.png")))


def test_the_same_seed_gives_the_same_bytes(cli_report, tmp_path):
    """Rerun through the API in one process (the command used two): every number written is the same, to the
    byte. The rerun leaves out the figures (the metrics do not depend on them) and the physics section (its
    MuJoCo runs are nine tenths of the time; ``test_the_physics_section_is_the_simulators`` holds them)."""
    out, _ = cli_report
    sections = [s for s in SECTIONS if s.key != "physics"]
    report = reproduce(tmp_path, ReportConfig(runs=RUNS, seed=SEED), sections=sections, workers=1, draw_figures=False)
    assert report.ok
    assert (tmp_path / "sweep.csv").read_bytes() == (out / "sweep.csv").read_bytes()
    rerun, whole = ((folder / "metrics.csv").read_text().splitlines() for folder in (tmp_path, out))
    names = {row.split(",", 1)[0] for row in rerun[1:]}
    assert len(names) > 80 and rerun == [row for row in whole if row.split(",", 1)[0] in names or row == whole[0]]
    rerun, whole = (json.loads((folder / "metrics.json").read_text()) for folder in (tmp_path, out))
    assert rerun["simulations"] == {name: whole["simulations"][name] for name in rerun["simulations"]}
    assert rerun["sections"] == {s.key: whole["sections"][s.key] for s in sections}
    assert rerun["verdicts"] == [v for v in whole["verdicts"] if v["section"] != "physics"]


def test_a_failed_experiment_is_reported_and_the_report_is_incomplete(tmp_path):
    """A section is a list of simulations and a builder; one whose simulation fails is marked, not lost."""
    broken = SectionBuilder(
        "broken", "A section whose experiment fails",
        lambda config: [Simulation("bad-gain", "line-4", {"controller.C1": -1.0})],
        lambda results, config: Content((Text(f"peak {results['bad-gain'].v.max()}"),)),
    )
    fine = SectionBuilder(
        "fine", "A section that works",
        lambda config: [Simulation("ok", "line-4", {"T": 0.5})],
        lambda results, config: Content((Text(f"peak speed {results['ok'].v.max():.3f} m/s"),)),
    )
    report = reproduce(tmp_path, ReportConfig(runs=2), sections=[broken, fine])
    assert not report.ok
    assert any("bad-gain" in p and "C1" in p for p in report.problems)
    md = (tmp_path / "report.md").read_text()
    assert "Incomplete" in md and "Not built" in md and "peak speed" in md
    assert not json.loads((tmp_path / "metrics.json").read_text())["complete"]


@pytest.mark.parametrize("kwargs", [{"runs": 1}, {"seed": -1}, {"lateral_errors": (1.0,)}, {"long_horizon": 5.0}])
def test_bad_report_settings_are_rejected(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        ReportConfig(**kwargs)


def test_importing_the_core_and_the_report_does_not_import_matplotlib():
    code = "import sys, biotrack, biotrack.report; assert 'matplotlib' not in sys.modules, 'matplotlib imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
