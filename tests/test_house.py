"""The house rules hold for this tree, and the checker finds each kind of breach it names."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import check_house  # noqa: E402


def test_this_tree_keeps_the_house_rules():
    assert check_house.check() == []


def _write(root: Path, files: dict) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_the_checker_finds_a_circle_an_upward_import_a_private_name_and_sizes(tmp_path):
    long_function = "def f():\n" + "    x = 1\n" * 70
    root = _write(
        tmp_path,
        {
            "scenes/__init__.py": "",
            "scenes/a.py": "from scenes import b\n",
            "scenes/b.py": "from scenes.a import thing\n",  # a ↔ b
            "scenes/up.py": "import approx\n",  # scenes imports nothing of ours
            "approx/__init__.py": "",
            "approx/private.py": "from scenes.a import _hidden\n",  # another package's private name
            "approx/long.py": long_function + "y = 0\n" * 450,  # > 500 lines, a 71-line function
        },
    )
    problems = "\n".join(check_house.check(root))
    assert "import circle: scenes.a → scenes.b → scenes.a" in problems
    assert "scenes/up.py:1: scenes imports approx" in problems
    assert "approx/private.py:1: imports scenes.a._hidden" in problems
    assert "approx/long.py: 521 lines" in problems
    assert "approx/long.py:1: f is 71 lines" in problems
