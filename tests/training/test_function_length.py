"""No function in src/futureduet/training/ is over 60 lines (issue 13: a Trainer you can read).

Counted from the `def` line to the last line of the body, docstring and comments included."""

import ast
from pathlib import Path

TRAINING = Path(__file__).resolve().parents[2] / "src" / "futureduet" / "training"
MAX_LINES = 60


def long_functions(folder: Path, limit: int = MAX_LINES) -> list[str]:
    out = []
    for path in sorted(folder.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    out.append(f"{path.name}:{node.lineno} {node.name} is {n} lines")
    return out


def test_no_training_function_is_over_60_lines():
    assert TRAINING.is_dir()
    assert long_functions(TRAINING) == []


def test_a_long_function_is_caught(tmp_path):
    (tmp_path / "m.py").write_text("def f():\n" + "    x = 1\n" * 61)
    assert long_functions(tmp_path) == ["m.py:1 f is 62 lines"]
