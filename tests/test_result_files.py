"""SimResult.load checks a file before it trusts it: format, members, dtypes, shapes, declared sizes (no
decompression bomb), finite histories; any malformed file gives one ResultFileError, and nothing is ever
unpickled."""

import io
import json
import zipfile

import numpy as np
import pytest

import biotrack
from biotrack.analysis.results import ResultFileError


@pytest.fixture(scope="module")
def result():
    return biotrack.simulate("line-noise", runs=2, seed=3)


def _arrays(result):
    return {k: v for k, v in vars(result).items() if isinstance(v, np.ndarray)}


def _write(path, meta, **arrays):
    with open(path, "wb") as fh:
        np.savez_compressed(fh, _meta=np.array(meta if isinstance(meta, str) else json.dumps(meta)), **arrays)
    return path


def _meta(result):
    return {"format": "biotrack-result-1", "scenario": result.scenario, "seed": result.seed}


def test_a_saved_result_loads_back_equal(tmp_path, result):
    result.save(tmp_path / "r.npz")
    back = biotrack.SimResult.load(tmp_path / "r.npz")
    for name, values in _arrays(result).items():
        assert np.array_equal(getattr(back, name), values, equal_nan=True), name
    assert back.scenario == result.scenario and back.seed == result.seed
    assert back.components == result.components and set(back.components) == {"controller", "filter", "plant"}
    assert back.filter is None and result.filter is not None  # the filter object stays in memory: never saved


def test_a_loaded_result_replays_the_scenarios_filter_and_refuses_one_given_in_its_place(tmp_path, result):
    result.save(tmp_path / "own.npz")
    back = biotrack.SimResult.load(tmp_path / "own.npz")
    assert back.consistency().nis.pooled == result.consistency().nis.pooled  # the scenario's filter, built anew, is the one that ran
    ekf = biotrack.load_scenario("line-noise", {"filter.type": "ekf"}).build_filter()
    given = biotrack.simulate("line-noise", runs=2, seed=3, filter=ekf)
    given.save(tmp_path / "given.npz")
    back = biotrack.SimResult.load(tmp_path / "given.npz")
    assert back.components["filter"] == {"class": "ExtendedKalmanFilter", "source": "given"}
    with pytest.raises(ValueError, match="filtered by the ExtendedKalmanFilter given to simulate in place of the scenario's ukf filter.*"
                                         "cannot replay its innovations"):
        back.consistency()


def _malformed(tmp_path, result):
    a = _arrays(result)
    meta = _meta(result)
    yield "text", lambda p: p.write_text("not an archive")
    yield "empty zip", lambda p: zipfile.ZipFile(p, "w").close()
    yield "truncated", lambda p: p.write_bytes((tmp_path / "good.npz").read_bytes()[:5000])
    yield "bad json", lambda p: _write(p, "{not json", **a)
    yield "meta not a string", lambda p: np.savez(p, _meta=np.arange(3), **a)
    yield "other format", lambda p: _write(p, {**meta, "format": "other"}, **a)
    yield "seed not an int", lambda p: _write(p, {**meta, "seed": "x"}, **a)
    yield "scenario not a table", lambda p: _write(p, {**meta, "scenario": [1]}, **a)
    yield "scenario invalid", lambda p: _write(p, {**meta, "scenario": {**meta["scenario"], "dt": -1}}, **a)
    yield "missing array", lambda p: _write(p, meta, **{k: v for k, v in a.items() if k != "v"})
    yield "unknown array", lambda p: _write(p, meta, extra=np.zeros(2), **a)
    yield "wrong-shaped v", lambda p: _write(p, meta, **{**a, "v": a["v"][:, :10]})
    yield "wrong-shaped pose", lambda p: _write(p, meta, **{**a, "true_pose": a["true_pose"][..., :2]})
    yield "wrong dtype", lambda p: _write(p, meta, **{**a, "w": a["w"].astype(np.float32)})
    yield "string array", lambda p: _write(p, meta, **{**a, "w": a["w"].astype(str)})
    yield "objects (pickle)", lambda p: np.savez(p, _meta=np.array(json.dumps(meta)), **{**a, "v": a["v"].astype(object)})
    yield "NaN pose", lambda p: _write(p, meta, **{**a, "true_pose": np.full_like(a["true_pose"], np.nan)})
    yield "components not a table", lambda p: _write(p, {**meta, "components": [1]}, **a)
    yield "components of no role", lambda p: _write(p, {**meta, "components": {"wheel": {"class": "W", "source": "given"}}}, **a)
    yield "components of no source", lambda p: _write(p, {**meta, "components": {"filter": {"class": "UKF", "source": "elsewhere"}}}, **a)
    yield "steps unlike the scenario", lambda p: _write(p, {**meta, "scenario": {**meta["scenario"], "T": 5.0}}, **a)
    deep = "[" * 100_000 + "]" * 100_000
    yield "deep json", lambda p: _write(p, deep, **a)


def test_every_malformed_file_gives_one_clear_error(tmp_path, result):
    result.save(tmp_path / "good.npz")
    for what, make in _malformed(tmp_path, result):
        path = tmp_path / f"{what}.npz"
        make(path)
        with pytest.raises(ResultFileError, match="not a sound biotrack result file") as info:
            biotrack.SimResult.load(path)
        assert isinstance(info.value, ValueError), what
        assert "\n" not in str(info.value), what


def test_a_decompression_bomb_is_refused_from_its_declared_sizes(tmp_path, result):
    meta = _meta(result)
    a = _arrays(result)
    path = tmp_path / "bomb.npz"
    # a covariance of 2 runs of 10^6 steps of zeros: 144 MB that compress to 140 kB
    steps = 10**6
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("_meta.npy", _npy(np.array(json.dumps(meta))))
        header = np.lib.format.header_data_from_array_1_0(np.zeros((2, steps + 1, 3, 3)))
        with zf.open("covariance.npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_1_0(fh, {**header, "shape": (2, steps + 1, 3, 3)})
            block = bytes(1 << 20)
            for _ in range(2 * (steps + 1) * 72 // len(block)):
                fh.write(block)
        for name, values in a.items():
            if name != "covariance":
                zf.writestr(f"{name}.npy", _npy(values))
    path.write_bytes(buf.getvalue())
    assert path.stat().st_size < 10**6
    with pytest.raises(ResultFileError, match="declare"):
        biotrack.SimResult.load(path, max_bytes=10**8)


def _npy(values):
    buf = io.BytesIO()
    np.lib.format.write_array(buf, values, allow_pickle=False)
    return buf.getvalue()


def test_a_member_that_declares_more_than_its_array_is_refused(tmp_path, result):
    a = _arrays(result)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("_meta.npy", _npy(np.array(json.dumps(_meta(result)))))
        for name, values in a.items():
            zf.writestr(f"{name}.npy", _npy(values) + (bytes(10**6) if name == "v" else b""))
    (tmp_path / "padded.npz").write_bytes(buf.getvalue())
    with pytest.raises(ResultFileError, match="declares"):
        biotrack.SimResult.load(tmp_path / "padded.npz")
