"""Fuzzing every loader (hypothesis, derandomized and bounded): any mutated input is either
accepted and valid, or rejected with the project's error -- never another exception, an
accepted invalid geometry, or a hang (each case has a 20 s alarm).

The mutators and the independent oracles are in ``fuzzing.py``; the larger one-off
campaign (one forked process per case) is ``benchmarks/fuzz_campaign.py``.
"""

import random
import signal
import tempfile
from pathlib import Path

import fuzzing
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

EXAMPLES = {"weights": 15}
"""Examples per loader (default 40); weights cases read a 5 MB file each."""


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    out = {}
    for key, cls in fuzzing.LOADERS.items():
        folder = tmp_path_factory.mktemp(f"seed-{key}")
        out[key] = (cls(), cls().seed(folder))
    return out


class _Hang(Exception):
    pass


def _alarm(*_):
    raise _Hang


def _check(seeds, key, mode, rng: random.Random):
    loader, files = seeds[key]
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(20)
    try:
        with tempfile.TemporaryDirectory() as work:
            outcome, detail = fuzzing.run_case(loader, files, Path(work), mode, rng)
    except _Hang:
        outcome, detail = "hang", "no answer in 20 s"
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert outcome in ("accepted-valid", "rejected"), f"{key} {mode}: {outcome}: {detail}"


def _property(key):
    @settings(
        max_examples=EXAMPLES.get(key, 40),
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )
    @given(mode=st.sampled_from(["bytes", "structure"]), rng=st.randoms(use_true_random=False))
    def test(seeds, mode, rng):
        _check(seeds, key, mode, rng)

    test.__name__ = f"test_fuzz_{key}"
    test.__doc__ = f"A mutated {fuzzing.LOADERS[key].name} input is accepted-valid or rejected."
    return test


test_fuzz_dataset = _property("dataset")
test_fuzz_model = _property("model")
test_fuzz_depth = _property("depth")
test_fuzz_color = _property("color")
test_fuzz_intrinsics = _property("intrinsics")
test_fuzz_pose = _property("pose")
test_fuzz_scenario = _property("scenario")
test_fuzz_object_set = _property("object_set")
test_fuzz_weights = _property("weights")
