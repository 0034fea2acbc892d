"""``softarm campaign``: spec expansion and seeds, a tiny campaign on a ``LocalCluster`` of two
worker processes (the table, resumption, a worker killed mid-campaign), the campaign page."""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from softarm.campaign import SpecError, expand, read_spec, run_campaign
from softarm.campaign.cell import cell_dir, finished_row
from softarm.campaign.spec import CampaignSpec, cell_seeds
from softarm.config import Safety, config_to_dict
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial

pq = pytest.importorskip("pyarrow.parquet")
distributed = pytest.importorskip("distributed")

# a short cycle rest so that a trial takes a fraction of a second
FAST = ["pick_and_place.settle_s=0.1", "pick_and_place.preroll_s=0.4"]


def _source(path: Path) -> Path:
    """A tiny saved learning state: config, a parameter-sheet model, a zero correction."""
    from softarm import pipeline
    from softarm.simconfig import load_config

    cfg = load_config(overrides=FAST)
    ax = AxisModel(
        eta=ParamPolynomial((8.5,)),
        T=ParamPolynomial((0.01,)),
        d=ParamPolynomial((0.1,)),
        k=ParamPolynomial((-1.0, 10.0)),
    )
    model = LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax)
    (path / "identify").mkdir(parents=True)
    (path / "joint").mkdir()
    model.save(path / "identify" / "model.json")
    (path / "config.yaml").write_text(yaml.safe_dump(config_to_dict(cfg)))
    n = pipeline.build_cycle(cfg.stack(), model).trajectory.n_samples
    corr = {"trial": 0, "alpha": [0.0] * n, "beta": [0.0] * n}
    (path / "joint" / "learnt_correction.json").write_text(json.dumps(corr))
    return path


def _spec(tmp: Path, trials: int = 2, variants: int = 2, seeds: int = 2) -> Path:
    names = ["nominal", "stiff-30", "gain+30", "flex14"][:variants]
    over: dict[str, dict[str, Any]] = {
        "nominal": {},
        "stiff-30": {"twin.joint.stiffness_per_bar_nm_rad": {"scale": 0.7}},
        "gain+30": {"twin.actuation.eta_nm_per_bar": {"scale": 1.3}},
        "flex14": {"twin.joint.flex_freq_hz": 14.0},
    }
    spec = {
        "name": "tiny",
        "seed": 5,
        "seeds": seeds,
        "set": FAST,
        "variants": {v: over[v] for v in names},
        "studies": [{"name": "learnt", "kind": "trials", "from_run": "source", "trials": trials}],
    }
    path = tmp / "tiny.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def dask_client() -> Iterator[Any]:
    """A local cluster of two worker processes (one thread each), shared by the tests."""
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        Client(cluster) as c,
    ):
        yield c


# ------------------------------------------------------------------ spec (no cluster)


def test_expand_grid_seeds_and_scales(tmp_path: Path) -> None:
    spec = read_spec(_spec(tmp_path, variants=3, seeds=3))
    cells = expand(spec, tmp_path)
    assert [c.id for c in cells[:3]] == [
        "learnt/nominal/seed0", "learnt/nominal/seed1", "learnt/nominal/seed2",
    ]  # fmt: skip
    assert len(cells) == 9
    seeds = cell_seeds(5, 3)
    assert [c.seed for c in cells if c.variant == "gain+30"] == seeds  # common random numbers
    assert len(set(seeds)) == 3
    gain = next(c for c in cells if c.variant == "gain+30")
    assert gain.values == {"twin.actuation.eta_nm_per_bar": pytest.approx(13.0)}
    assert gain.overrides[: len(FAST)] == tuple(FAST)
    assert gain.source == str((tmp_path / "source").resolve())
    assert expand(spec, tmp_path) == cells  # deterministic
    assert len({c.digest() for c in cells}) == 9


def test_random_sample_is_deterministic_and_in_range(tmp_path: Path) -> None:
    data = {
        "name": "s",
        "seed": 2,
        "studies": [
            {
                "name": "mass",
                "kind": "pipeline",
                "sample": {"n": 4, "ranges": {"pick_and_place.object_mass_kg": [0.05, 0.35]}},
            }
        ],
    }
    a = expand(CampaignSpec.model_validate(data), tmp_path)
    b = expand(CampaignSpec.model_validate(data), tmp_path)
    assert a == b and len(a) == 4
    masses = [c.values["pick_and_place.object_mass_kg"] for c in a]
    assert all(0.05 <= m <= 0.35 for m in masses) and len(set(masses)) == 4


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"variants": {"x": {"twin.joint.nope": 1.0}}}, "nope"),
        ({"variants": {"x": {"twin.joint.flex_freq_hz": -1.0}}}, "flex_freq_hz"),
        ({"variants": {"x": {"twin.joint.nope": {"scale": 2}}}}, "not a configuration field"),
        ({"studies": [{"name": "t", "kind": "trials", "trials": 1}]}, "from_run or from_cell"),
        ({"studies": [{"name": "t", "kind": "learn"}]}, "kind learn needs from_run"),
        (
            {"studies": [{"name": "t", "kind": "pipeline", "from_run": "x"}]},
            "takes no from_run",
        ),
        (
            {"studies": [{"name": "t", "kind": "trials", "from_cell": "a/b/seed0"}]},
            "not a pipeline cell",
        ),
        ({"studies": [{"name": "t", "kind": "pipeline", "variants": ["zz"]}]}, "unknown variant"),
    ],
)
def test_bad_specs_are_refused_naming_the_field(
    tmp_path: Path, patch: dict[str, Any], message: str
) -> None:
    data: dict[str, Any] = {
        "name": "bad",
        "variants": {"x": {}},
        "studies": [{"name": "p", "kind": "pipeline"}],
    }
    data.update(patch)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SpecError, match=message):
        expand(read_spec(path), tmp_path)


def test_cli_refuses_a_bad_spec_with_exit_2(tmp_path: Path) -> None:
    from softarm.cli import app

    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nstudies: []\nunknown: 1\n")
    res = CliRunner().invoke(app, ["campaign", str(path), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2
    assert "unknown" in res.output
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ on a LocalCluster


def test_tiny_campaign_table_resume_and_page(tmp_path: Path, dask_client: Any) -> None:
    _source(tmp_path / "source")
    spec = _spec(tmp_path)
    out = tmp_path / "camp"
    res = run_campaign(spec, out, dask_client=dask_client, echo=lambda _m: None)
    assert not res.errors and len(res.ran) == 4 and not res.skipped
    table = pq.read_table(out / "results.parquet").to_pylist()
    ids = sorted(c.id for c in expand(read_spec(spec), tmp_path))
    assert sorted(r["cell"] for r in table) == ids
    assert all(r["status"] == "ok" and r["trials"] == 2 for r in table)
    assert {r["seed"] for r in table} == set(cell_seeds(5, 2))
    assert len({r["worker"] for r in table}) >= 1
    trials = pq.read_table(out / "trials.parquet").to_pylist()
    assert len(trials) == 8
    assert sum(t["success"] for t in trials) == sum(r["successes"] for r in table)
    # the return's worst error per cell is that of its successful trials
    # every trial measures the return; a cell's worst is over its successful trials only
    assert all(math.isfinite(t["return_max_error_deg_alpha"]) for t in trials)
    assert all(1.0 < t["setpoint_max_bar"] <= 3.0 and t["clamped_samples"] >= 0 for t in trials)
    # what the bellows reached, within SAFETY.md R1's bound on the peak (the limit + the margin)
    peak = Safety().max_pressure_bar + Safety().trip_margin_bar
    assert all(1.0 < t["measured_max_bar"] < peak for t in trials)
    for r in table:
        mine = [t["return_max_error_deg_alpha"] for t in trials if t["cell"] == r["cell"]]
        ok = [v for v, t in zip(mine, [t for t in trials if t["cell"] == r["cell"]], strict=True)
              if t["success"]]  # fmt: skip
        want = max(ok) if ok else None
        assert r["return_max_error_deg_alpha_worst"] == (pytest.approx(want) if ok else None)
    assert (out / "results.csv").read_text().count("\n") == 5
    # the same cell twice gives the same trials (deterministic seeds)
    rec = json.loads((cell_dir(out, "learnt/nominal/seed0") / "row.json").read_text())
    assert rec["digest"] == expand(read_spec(spec), tmp_path)[0].digest()

    before = {r["cell"]: r for r in table}
    again = run_campaign(spec, out, resume=True, dask_client=dask_client, echo=lambda _m: None)
    assert sorted(again.skipped) == sorted(before) and not again.ran
    after = {r["cell"]: r for r in pq.read_table(out / "results.parquet").to_pylist()}
    assert after == before  # nothing rerun: same rows, same finish times and workers

    from softarm.report import build_report

    page = build_report(out).html.read_text()
    assert "stiff-30" in page and "data:image/png;base64" in page
    assert all((out / "figures" / f).is_file() for f in ("success_rate.png", "errors.png"))


def _worker_pids(c: Any) -> dict[str, int]:
    return dict(c.run(os.getpid))


@pytest.mark.realtime  # a worker killed and restarted within deadlines
def test_killing_a_worker_loses_no_finished_cell(tmp_path: Path, dask_client: Any) -> None:
    _source(tmp_path / "source")
    spec = _spec(tmp_path, trials=3, variants=4, seeds=2)
    out = tmp_path / "camp"
    cells = expand(read_spec(spec), tmp_path)
    seen: dict[str, dict[str, Any]] = {}
    killed: list[int] = []

    def killer() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            done = {c.id: r for c in cells if (r := finished_row(cell_dir(out, c.id)))}
            busy = {w for w, tasks in dask_client.processing().items() if tasks}
            if done and busy:
                seen.update(done)
                pid = _worker_pids(dask_client)[sorted(busy)[0]]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
            time.sleep(0.05)

    t = threading.Thread(target=killer)
    t.start()
    res = run_campaign(spec, out, dask_client=dask_client, echo=lambda _m: None)
    t.join()
    assert killed, "no worker was killed (the campaign ended first)"
    assert not res.errors
    rows = {r["cell"]: r for r in pq.read_table(out / "results.parquet").to_pylist()}
    assert sorted(rows) == sorted(c.id for c in cells)
    for cid, row in seen.items():  # finished before the kill: kept as they were
        assert rows[cid] == row
    for c in cells:  # every cell has its trials exactly once, in order
        recs = (cell_dir(out, c.id) / "trials" / "manifest.jsonl").read_text().splitlines()
        assert [json.loads(x)["trial"] for x in recs] == [0, 1, 2]
    assert all(r["status"] == "ok" and r["trials"] == 3 for r in rows.values())
    # the cluster got its worker back (the nanny restarts it, warmed up again)
    deadline = time.monotonic() + 60
    while len(dask_client.scheduler_info()["workers"]) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert len(dask_client.scheduler_info()["workers"]) == 2


@pytest.mark.parametrize("unknown", [True, False])
def test_trials_cell_of_an_unknown_mass_uses_the_sources_calibration(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, unknown: bool
) -> None:
    """A trials cell with the mass unknown to the stack runs with the source's mass calibration
    (copied into the cell); with a known mass nothing is copied."""
    from softarm import pipeline
    from softarm.campaign.cell import trials_from
    from softarm.pipeline.mass_calibration import load_calibration
    from softarm.simconfig import load_config

    source = _source(tmp_path / "source")
    calib = {"gain": 0.82, "bias_nm": -0.06}
    (source / "mass_calibration").mkdir()
    (source / "mass_calibration" / "calibration.json").write_text(json.dumps(calib))
    prior = ["pick_and_place.object_mass_prior_kg=[0.05, 0.35]"] if unknown else []
    cfg = load_config(overrides=FAST + prior).stack()
    seen: list[Any] = []

    def fake_run_trials(cfg: Any, twin: Any, model: Any, cycle: Any, run_dir: Path, *a: Any):
        seen.append(load_calibration(run_dir))
        return []

    monkeypatch.setattr(pipeline, "run_trials", fake_run_trials)
    trials_from(cfg, None, source, tmp_path / "cell", 1)
    assert seen == [calib if unknown else None]
