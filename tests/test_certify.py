"""validation.bench.certify: the device certification of the time of impact as a benchmark record; planted errors
make it fail; the record survives merges and is the report's one line."""

import json

import numpy as np
import pytest

from validation.bench import certify, records
from validation.toi_cases import as_device_inputs, closing_cases

CASES = 200


def run(tmp_path, *extra):
    rc = certify.main(["--cases", str(CASES), "--batch", "80", "--workers", "0", "--out", str(tmp_path), *extra])
    data = json.loads(next(tmp_path.glob("bench*.json")).read_text())
    (rec,) = data["certifications"]
    return rc, rec


def test_the_device_certifies_its_time_of_impact(tmp_path):
    rc, rec = run(tmp_path, "--seed", "7")
    assert rc == 0
    assert rec["kind"] == "certification" and rec["complete"]
    assert (rec["cases"], rec["missed"], rec["late"], rec["early"], rec["beyond_bound"]) == (CASES, 0, 0, 0, 0)
    assert rec["seeds"] == [7, 8, 9]  # 80 + 80 + 40
    assert rec["touches"] > CASES // 4  # contacts to miss or time late: the planted errors below have work to do
    for key in ("device", "date", "started", "seconds"):
        assert rec[key] not in (None, "")


def later(*cases):
    t = certify.toi.certified_toi(*cases)
    return np.where(np.isfinite(t), np.minimum(t + 1e-3, 1.0), t).astype(np.float32)


def no_hit(*cases):
    return np.full(len(cases[0]), np.inf, np.float32)


@pytest.mark.parametrize("planted, counted", [(later, "late"), (no_hit, "missed")])
def test_a_planted_error_fails_the_certification(tmp_path, monkeypatch, planted, counted):
    monkeypatch.setattr(certify, "device_toi", planted)
    rc, rec = run(tmp_path)
    assert rc == 1 and rec["cases"] == CASES
    assert rec[counted] > 0, rec
    if counted == "missed":
        assert rec["missed"] == rec["touches"]


def test_the_same_cases_as_the_toi_tests():
    """One generator: the tests' cases and the certification's, from the same seed, are the same rows."""
    a = as_device_inputs(closing_cases(np.random.default_rng(3), 50))
    b = as_device_inputs(closing_cases(np.random.default_rng(3), 50))
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)


def certification(device, started, **counts):
    return {"kind": "certification", "device": device, "date": started[:10], "started": started, "cases": 10,
            "missed": 0, "late": 0, "seeds": [1], "seconds": 1.0, **counts}


def test_merge_keeps_the_certification_records(tmp_path):
    first = certification("GPU A", "2027-01-01T10:00:00")
    call = {"runs": [], "records": [], "certifications": [first]}
    records.merge(call, tmp_path)
    records.merge(call, tmp_path)  # the same call twice: kept once
    data = json.loads((tmp_path / "bench.json").read_text())
    assert data["certifications"] == [first]
    # a benchmark run written afterwards keeps them (its own runs and records beside)
    run_ = {"device": "GPU A", "date": "2027-01-02", "started": "2027-01-02T09:00:00", "scenes": ["curtain"]}
    rec = {"device": "GPU A", "date": "2027-01-02", "scene": "curtain", "method": "spatial-hash", "n": 100}
    records.write(tmp_path, run_, [rec], sim=False, with_plot=False)
    second = certification("GPU A", "2027-01-03T10:00:00", late=2)
    records.merge({"runs": [], "records": [], "certifications": [second]}, tmp_path)
    data = json.loads((tmp_path / "bench.json").read_text())
    assert data["certifications"] == [first, second] and data["records"] == [rec]


def test_the_report_line_is_the_latest_per_device(monkeypatch):
    assert records.certification_line(None).endswith("not measured.")
    assert records.certification_line({"runs": [], "records": []}).endswith("not measured.")
    data = {"runs": [], "records": [], "certifications": [
        certification("GPU A", "2027-01-03T10:00:00", cases=10_000_000, late=1),
        certification("GPU A", "2027-01-01T10:00:00"),
        certification("GPU B", "2027-01-02T10:00:00", cases=20, missed=3)]}
    line = records.certification_line(data)
    assert "10,000,000 cases, missed 0, late 1, on GPU A, 2027-01-03" in line
    assert "20 cases, missed 3, late 0, on GPU B, 2027-01-02" in line
    assert line.count("cases") == 2
    from validation.report import render_stored

    monkeypatch.setattr(render_stored, "bench_data", lambda: data)
    assert any("10,000,000 cases, missed 0, late 1, on GPU A" in s for s in render_stored.bench_summary())
    monkeypatch.setattr(render_stored, "bench_data", lambda: None)
    assert any("not measured" in s for s in render_stored.bench_summary())
