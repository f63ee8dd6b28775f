import json
import subprocess
import sys


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "biotrack", *args], capture_output=True, text=True, check=True).stdout


def test_list_names_every_experiment():
    out = _cli("list")
    for name in ("line-4", "line-noise", "circle-1.5", "ellipse", "high-noise"):
        assert name in out


def test_run_json_has_every_metric_per_run():
    out = json.loads(_cli("run", "line-noise", "--runs", "3", "--seed", "4", "--json", "--set", "T=1.0"))
    assert out["scenario"] == "line-noise"
    for name in ("peak_speed", "initial_speed_jump", "peak_accel", "peak_angular_accel", "tracking_rmse",
                 "final_error", "estimation_rmse", "measurement_rmse", "command_roughness"):
        assert len(out["metrics"][name]["per_run"]) == 3
        assert abs(out["metrics"][name]["mean"] - sum(out["metrics"][name]["per_run"]) / 3) < 1e-12


def test_set_overrides_reach_the_simulation():
    out = json.loads(_cli("run", "circle-1", "--json", "--set", "controller.type=backstepping", "--set", "start=[0,-0.8,0]", "--set", "T=0.5"))
    assert abs(out["metrics"]["initial_speed_jump"]["mean"] - 1.0) < 1e-9


def test_run_prints_a_table(tmp_path):
    out = _cli("run", "line-4", "--set", "T=1.0", "--save", str(tmp_path / "r.npz"))
    assert "peak_speed" in out and (tmp_path / "r.npz").exists()
