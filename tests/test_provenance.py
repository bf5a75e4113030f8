"""Results files and the code they measured (``drake_hiergrasp.provenance``)."""

import json
from pathlib import Path

from drake_hiergrasp import provenance
from drake_hiergrasp.provenance import loaded_code, source_fingerprint, stale_results

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "experiments" / "results"

CODE = '''"""A module."""

def f(x):
    """Doubles x."""
    return 2 * x  # twice
'''


def test_fingerprint_ignores_docstrings_comments_and_formatting():
    reformatted = "def f(x):\n    return 2*x\n"
    assert source_fingerprint(CODE) == source_fingerprint(reformatted)
    assert source_fingerprint(CODE) != source_fingerprint(CODE.replace("2 * x", "3 * x"))


def test_loaded_code_lists_the_package_modules_of_this_process():
    code = loaded_code()
    assert "drake_hiergrasp.provenance" in code
    assert all(name.startswith("drake_hiergrasp") for name in code)
    assert code["drake_hiergrasp.provenance"] == source_fingerprint(
        Path(provenance.__file__).read_text()
    )


def test_a_result_older_than_its_code_is_stale(tmp_path):
    fresh = {"command": "python experiments/x.py", "code": loaded_code()}
    old = dict(fresh, code=dict(fresh["code"], **{"drake_hiergrasp.provenance": "0" * 16}))
    gone = dict(fresh, code={"drake_hiergrasp.no_such_module": "0" * 16})
    for name, result in (("fresh", fresh), ("old", old), ("gone", gone)):
        (tmp_path / f"{name}.json").write_text(json.dumps(result))
    (tmp_path / "no_code.json").write_text(json.dumps({"command": "x"}))
    (tmp_path / "broken.json").write_text("{")
    stale = {s.path.stem: s for s in stale_results(tmp_path)}
    assert set(stale) == {"old", "gone"}
    assert stale["old"].changed == ("drake_hiergrasp.provenance",)
    assert "regenerate it: python experiments/x.py" in str(stale["old"])


def test_no_committed_result_is_older_than_the_code_it_measures():
    stale = stale_results(RESULTS)
    assert not stale, "\n".join(map(str, stale))
