"""The dependency arrows: emulator and dut_shim import only dbc; dbc imports nothing of ours.

``forbidden_imports`` is also run against a deliberately bad module so this test can fail.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OURS = {"bench", "dbc", "emulator", "dut_shim"}
ALLOWED = {"dbc": set(), "emulator": {"dbc"}, "dut_shim": {"dbc"}, "bench": {"dbc", "emulator", "dut_shim"}}


def imported_packages(source: str) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in ("import_module", "__import__"):
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                out.add(node.args[0].value.split(".")[0])
    return out


def forbidden_imports(package: str, source: str) -> set[str]:
    return (imported_packages(source) & OURS) - ALLOWED[package] - {package}


def test_arrows():
    bad = []
    for package in ALLOWED:
        for path in sorted((ROOT / package).rglob("*.py")):
            for target in forbidden_imports(package, path.read_text()):
                bad.append(f"{path.relative_to(ROOT)} imports {target}")
    assert not bad, "forbidden imports:\n" + "\n".join(bad)


def test_the_check_can_fail():
    assert forbidden_imports("dut_shim", "import emulator\n") == {"emulator"}
    assert forbidden_imports("dut_shim", "from emulator.physics import x\n") == {"emulator"}
    assert forbidden_imports("emulator", "from bench import cli\n") == {"bench"}
    assert forbidden_imports("dbc", "import dut_shim.core\n") == {"dut_shim"}
    assert forbidden_imports("dut_shim", "import importlib\nimportlib.import_module('emulator')\n") == {"emulator"}
    assert forbidden_imports("dut_shim", "import dbc\nimport numpy\n") == set()


def test_nothing_imports_bench_but_bench():
    for package in ("dbc", "emulator", "dut_shim"):
        for path in (ROOT / package).rglob("*.py"):
            assert "bench" not in imported_packages(path.read_text()), path
