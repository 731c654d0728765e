"""NLPs compiled to C (rowbag.control.compiled): same commands bit for bit, cache keys, fallbacks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rowbag.config import NmpcConfig
from rowbag.control import compiled, ocp
from rowbag.control.nmpc import NmpcController
from rowbag.types import Line

CFG = NmpcConfig(horizon=4)  # a small NLP: compiles in ~2 s
LEFT, RIGHT = Line(0.02, 1.0), Line(0.02, -1.0)
OBSTACLES = np.array([[1.0, 0.1], [1.1, 0.2], [0.9, -0.1]])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ROWBAG_CACHE_DIR", str(tmp_path))
    return tmp_path / "nmpc"


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler")
def test_compiled_nlp_gives_the_interpreted_commands_bit_for_bit(cache, monkeypatch):
    interpreted, fast = NmpcController(CFG), NmpcController(CFG, compiled="on")
    interpreted.warm_up(full=False)
    fast.warm_up(full=False)
    built = {k: p.solver for k, p in fast._problems.items()}
    assert fast.wait_compiled(120)
    assert len(list(cache.glob("*.so"))) == 2 and not list(cache.glob("*.lock")) and not list(cache.glob("*.c"))
    assert all(fast._problems[k].solver is not s for k, s in built.items())  # swapped in
    last = (0.3, 0.0)
    for i in range(6):
        obst = OBSTACLES if i % 2 else None
        a, b = interpreted.solve(LEFT, RIGHT, obst, last), fast.solve(LEFT, RIGHT, obst, last)
        assert (a.v, a.w, a.objective, a.iterations) == (b.v, b.w, b.objective, b.iterations)
        assert np.array_equal(a.controls, b.controls)
        last = (a.v, a.w)
    reference = NmpcController(CFG).solve(LEFT, RIGHT, OBSTACLES, (0.3, 0.0))
    # a later process: the NLPs come straight from the cached libraries, never built symbolically
    monkeypatch.setattr(ocp, "_fatrop_nlp", lambda *a: pytest.fail("built symbolically"))
    again = NmpcController(CFG, compiled="cached")
    again.warm_up(full=False)
    r = again.solve(LEFT, RIGHT, OBSTACLES, (0.3, 0.0))
    assert (r.v, r.w, r.objective, r.iterations) == (reference.v, reference.w, reference.objective, reference.iterations)


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler")
def test_an_unloadable_cached_library_is_built_symbolically_with_a_warning(cache, monkeypatch):
    monkeypatch.setattr(compiled, "warnings", compiled.WarningCounter())
    cache.mkdir(parents=True)
    key = compiled.nlp_key(CFG, 0, CFG.solver)
    (cache / f"{key}.so").write_bytes(b"not a library")
    c = NmpcController(CFG, compiled="cached")
    prob = c.problem(0)
    assert compiled.warnings.counts.get("compile:load", 0) >= 1
    assert c.solve(LEFT, RIGHT, None, (0.3, 0.0)).v == NmpcController(CFG).solve(LEFT, RIGHT, None, (0.3, 0.0)).v
    assert prob.per_step == 0


def test_cached_mode_never_compiles(cache):
    c = NmpcController(CFG, compiled="cached")
    c.warm_up(full=False)
    assert not cache.exists() or not any(cache.iterdir())
    assert c.solve(LEFT, RIGHT, None, (0.3, 0.0)).source == "nmpc"


def test_without_a_compiler_the_nlp_stays_interpreted_with_one_warning(cache, monkeypatch):
    monkeypatch.setattr(compiled, "compiler", lambda: None)
    monkeypatch.setattr(compiled, "warnings", compiled.WarningCounter())
    c = NmpcController(CFG, compiled="on")
    c.warm_up(full=False)
    assert compiled.warnings.counts == {"compile:no-compiler": 2}
    assert c.wait_compiled(0.1)  # nothing pending
    assert c.solve(LEFT, RIGHT, OBSTACLES, (0.3, 0.0)).source == "nmpc"


def test_the_key_depends_on_every_nmpc_value_and_the_problem():
    base = compiled.nlp_key(CFG, 8, "fatrop")
    assert base == compiled.nlp_key(NmpcConfig(horizon=4), 8, "fatrop")
    assert base != compiled.nlp_key(dataclasses.replace(CFG, k_lane=1.5), 8, "fatrop")
    assert base != compiled.nlp_key(CFG, 16, "fatrop")
    assert base != compiled.nlp_key(CFG, 8, "ipopt")


@pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler")
def test_sample_bag_replays_byte_identical_with_compiled_nlps(cache, tmp_path, monkeypatch):
    """A sample bag replayed with compiled NLPs (horizon 4: they compile in seconds) gives the
    interpreted replay's frames.csv and replay.mcap byte for byte."""
    from rowbag.config import Config
    from rowbag.replay import replay_bag
    from tests.conftest import SAMPLE_DATA

    cfg = Config()
    cfg.nmpc = dataclasses.replace(cfg.nmpc, horizon=4)
    warm = NmpcController(cfg.nmpc, compiled="on")
    warm.warm_up(full=False)
    assert warm.wait_compiled(120)
    bag = SAMPLE_DATA / "straight_vlp16.mcap"
    loaded = []
    load = compiled.CompiledNlps.prebuilt
    monkeypatch.setattr(compiled.CompiledNlps, "prebuilt",
                        lambda self, *a: loaded.append((self.mode, load(self, *a))) or loaded[-1][1])
    out = {}
    for mode in ("off", "on"):
        cfg.replay = dataclasses.replace(cfg.replay, nmpc_compile=mode)
        replay_bag(bag, tmp_path / mode, cfg, timings=False, progress=False, pipeline="off")
        out[mode] = [(tmp_path / mode / f).read_bytes() for f in ("frames.csv", "replay.mcap", "events.jsonl")]
    on = [p for mode, p in loaded if mode == "on"]
    assert on and all(p is not None for p in on)  # the "on" replay solved with the compiled NLPs
    assert out["on"] == out["off"]
