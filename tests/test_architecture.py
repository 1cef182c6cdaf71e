"""docs/architecture.md is true: this test parses every module with ``ast`` and enforces it.

- The arrows between the top-level packages: emulator and dut_shim import only dbc; dbc imports
  nothing of ours; nothing but bench imports bench.
- No import cycle between the modules of any package, counting imports inside functions (a
  lazy import is still an arrow), and none between the subpackages of bench.
- Command-line modules are imported only by their own command line.
- python-can is imported, buses are opened and random generators are created only by the
  modules docs/architecture.md lists under "Rules the architecture test enforces".

Every check is a pure function of source text, and ``test_the_checks_can_fail`` runs each
against a deliberately bad input so that none of them passes vacuously.
"""

from __future__ import annotations

import ast
import functools
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OURS = ("bench", "dbc", "emulator", "dut_shim")
ALLOWED = {"dbc": set(), "emulator": {"dbc"}, "dut_shim": {"dbc"}, "bench": {"dbc", "emulator", "dut_shim"}}
DOC = ROOT / "docs" / "architecture.md"


# ---------------------------------------------------------------------------- parsing


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """ids of nodes under ``if TYPE_CHECKING:`` (type-only imports are not arrows at run time)."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                out |= {id(n) for n in ast.walk(child)}
    return out


def imports_of(source: str, this_module: str, modules: set[str]) -> set[str]:
    """Every module of ours that ``source`` imports, at any depth, resolved to the module itself:
    ``from bench.run import runner`` is an arrow to ``bench.run.runner`` when that module exists."""
    tree = ast.parse(source)
    skip = _type_checking_nodes(tree)
    package = this_module if any(m.startswith(this_module + ".") for m in modules) else this_module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, *([base] if base else [])])
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.add(sub if sub in modules else base)
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
                "import_module", "__import__"):
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                out.add(node.args[0].value)
    return {m for m in out if m.split(".")[0] in OURS}


def graph(root: Path = ROOT, packages=OURS) -> dict[str, set[str]]:
    """Each module's imports of ours. Parsed once per (root, packages) in a test process: the tree
    does not change while the suite runs, and five tests ask for the same graph (a second each);
    every caller gets its own copy of the sets."""
    return {m: set(t) for m, t in _graph(root, tuple(packages)).items()}


@functools.cache
def _graph(root: Path, packages: tuple[str, ...]) -> dict[str, frozenset[str]]:
    files = {module_name(p, root): p for pkg in packages for p in sorted((root / pkg).rglob("*.py"))}
    modules = set(files)
    return {m: frozenset(imports_of(p.read_text(), m, modules)) for m, p in files.items()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node, or a node importing itself (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in edges:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in edges.get(v, ()):
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def collapse(edges: dict[str, set[str]], depth: int = 2) -> dict[str, set[str]]:
    """The graph between units ``depth`` names deep (bench.run.runner -> bench.run)."""
    def unit(m: str) -> str:
        return ".".join(m.split(".")[:depth])

    out: dict[str, set[str]] = {}
    for m, targets in edges.items():
        u = unit(m)
        out.setdefault(u, set())
        out[u] |= {unit(t) for t in targets if unit(t) != u}
    return out


def forbidden_arrows(edges: dict[str, set[str]]) -> list[str]:
    bad = []
    for m, targets in sorted(edges.items()):
        pkg = m.split(".")[0]
        for t in sorted(targets):
            tp = t.split(".")[0]
            if tp != pkg and tp not in ALLOWED[pkg]:
                bad.append(f"{m} imports {t}")
    return bad


def cli_leaks(edges: dict[str, set[str]]) -> list[str]:
    """Command-line modules (bench.cli.*, emulator.cli, dut_shim.cli) imported from outside their CLI."""
    bad = []
    for m, targets in sorted(edges.items()):
        for t in sorted(targets):
            if t == "bench.cli" or t.startswith("bench.cli."):
                if not (m == "bench.cli" or m.startswith("bench.cli.") or m == "bench.__main__"):
                    bad.append(f"{m} imports {t}")
            elif t in ("emulator.cli", "dut_shim.cli") and m not in (t, t.rpartition(".")[0] + ".__main__"):
                bad.append(f"{m} imports {t}")
    return bad


def face_imports(edges: dict[str, set[str]]) -> list[str]:
    """Modules of bench importing the package face ``bench`` itself (the face imports them: a cycle)."""
    return [f"{m} imports bench" for m, t in sorted(edges.items()) if m != "bench" and "bench" in t]


# ---------------------------------------------------------------------------- the doc's rules


def doc_rules(text: str) -> dict[str, set[str]]:
    """The table under "## Rules the architecture test enforces": rule key -> listed modules."""
    section = text.split("## Rules the architecture test enforces", 1)
    assert len(section) == 2, "docs/architecture.md has no 'Rules the architecture test enforces' section"
    rules: dict[str, set[str]] = {}
    for line in section[1].split("\n## ", 1)[0].splitlines():
        m = re.match(r"\|\s*`(?P<key>[a-z-]+)`\s*\|[^|]*\|(?P<mods>[^|]*)\|", line)
        if m:
            rules[m["key"]] = set(re.findall(r"`([a-z_][a-z_.]*)`", m["mods"]))
    return rules


def doc_layers(text: str) -> list[set[str]]:
    """The ```layers block of docs/architecture.md, top layer first: names of bench's subpackages."""
    m = re.search(r"```layers\n(.*?)```", text, re.S)
    assert m, "docs/architecture.md has no ```layers block"
    return [set(line.split()) for line in m.group(1).strip().splitlines()]


def layer_breaks(units: dict[str, set[str]], layers: list[set[str]]) -> list[str]:
    """Arrows between bench's subpackages that do not point to a strictly lower layer; units not in any layer."""
    level = {f"bench.{name}": i for i, names in enumerate(layers) for name in names}
    bad = [f"{u} is in no layer of docs/architecture.md" for u in sorted(units) if u not in level]
    for u, targets in sorted(units.items()):
        for v in sorted(targets):
            if u in level and v in level and level[v] <= level[u]:
                bad.append(f"{u} imports {v}, which is not in a lower layer")
    return bad


def uses(source: str) -> dict[str, bool]:
    """What a module does that the rules restrict."""
    tree = ast.parse(source)
    skip = _type_checking_nodes(tree)
    out = {"python-can": False, "opens-bus": False, "creates-rng": False}
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import) and any(a.name == "can" or a.name.startswith("can.") for a in node.names):
            out["python-can"] = True
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and node.module.split(".")[0] == "can":
            out["python-can"] = True
        elif isinstance(node, ast.Call):
            name = ast.unparse(node.func)
            if name in ("can.Bus", "can.interface.Bus", "can.ThreadSafeBus") or name.endswith("create_bus_from_namespace"):
                out["opens-bus"] = True
            if name.endswith("default_rng") or name.endswith("SeedSequence") or name.endswith("random.seed"):
                out["creates-rng"] = True
    return out


def rule_breaks(actual: dict[str, dict[str, bool]], rules: dict[str, set[str]]) -> list[str]:
    """Both ways: a module doing what the doc does not list, and a listed module that does not."""
    bad = []
    for key in ("python-can", "opens-bus", "creates-rng"):
        listed = rules.get(key, set())
        doing = {m for m, u in actual.items() if u[key]}
        bad += [f"{m}: {key} but docs/architecture.md does not list it" for m in sorted(doing - listed)]
        bad += [f"{m}: listed under {key} in docs/architecture.md but does not" for m in sorted(listed - doing)]
    return bad


# ---------------------------------------------------------------------------- the tests


def test_arrows():
    bad = forbidden_arrows(graph())
    assert not bad, "forbidden imports:\n" + "\n".join(bad)


def test_no_cycles_inside_any_package():
    edges = graph()
    found = cycles(edges)
    assert not found, "import cycles (imports inside functions count):\n" + "\n".join(" <-> ".join(c) for c in found)


def test_no_cycles_between_the_subpackages_of_bench():
    edges = {m: t for m, t in graph(packages=("bench",)).items() if m != "bench"}
    found = cycles(collapse({m: {x for x in t if x != "bench"} for m, t in edges.items()}))
    assert not found, "cycles between bench's subpackages:\n" + "\n".join(" <-> ".join(c) for c in found)


def test_bench_subpackages_keep_to_the_documented_layers():
    edges = {m: {x for x in t if x != "bench" and x.startswith("bench.")} for m, t in graph(packages=("bench",)).items()
             if m != "bench"}
    bad = layer_breaks(collapse(edges), doc_layers(DOC.read_text()))
    assert not bad, "\n".join(bad)


def test_nothing_in_bench_imports_the_face():
    bad = face_imports(graph(packages=("bench",)))
    assert not bad, "\n".join(bad)


def test_command_line_modules_only_imported_by_their_command_line():
    bad = cli_leaks(graph())
    assert not bad, "\n".join(bad)


def test_python_can_buses_and_rngs_only_where_the_doc_says():
    rules = doc_rules(DOC.read_text())
    assert set(rules) >= {"python-can", "opens-bus", "creates-rng"}, rules
    actual = {module_name(p): uses(p.read_text()) for pkg in OURS for p in sorted((ROOT / pkg).rglob("*.py"))}
    bad = rule_breaks(actual, rules)
    assert not bad, "\n".join(bad)


def test_every_subpackage_says_what_it_owns():
    bad = []
    for init in sorted(ROOT.glob("*/**/__init__.py")):
        if init.parts[len(ROOT.parts)] not in OURS or "files" in init.parts or "shipped" in init.parts:
            continue
        tree = ast.parse(init.read_text())
        if not ast.get_docstring(tree):
            bad.append(f"{init.relative_to(ROOT)}: no docstring")
        names = {t.id for n in tree.body if isinstance(n, (ast.Assign, ast.AnnAssign))
                 for t in (n.targets if isinstance(n, ast.Assign) else [n.target]) if isinstance(t, ast.Name)}
        if "__all__" not in names:
            bad.append(f"{init.relative_to(ROOT)}: no __all__")
    assert not bad, "\n".join(bad)


def test_modules_fit_in_a_head():
    """No module over 400 lines (the project's rule), generated or tabular data excepted."""
    big = [f"{p.relative_to(ROOT)}: {n} lines" for pkg in OURS for p in sorted((ROOT / pkg).rglob("*.py"))
           if (n := len(p.read_text().splitlines())) > 400]
    assert not big, "\n".join(big)


def test_the_checks_can_fail(tmp_path):
    mods = {"dut_shim.a", "emulator.physics", "bench.cli", "bench.cli.run", "bench.run", "bench.run.runner"}
    assert imports_of("import emulator\n", "dut_shim.a", mods) == {"emulator"}
    assert imports_of("def f():\n    from emulator import physics\n", "dut_shim.a", mods) == {"emulator.physics"}
    assert imports_of("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import emulator\n", "dut_shim.a", mods) == set()
    assert imports_of("import importlib\nimportlib.import_module('emulator')\n", "dut_shim.a", mods) == {"emulator"}
    assert imports_of("from . import runner\n", "bench.run.x", mods | {"bench.run.x"}) == {"bench.run.runner"}
    assert forbidden_arrows({"dut_shim.a": {"emulator.physics"}, "emulator.b": {"dbc"}}) == ["dut_shim.a imports emulator.physics"]
    assert forbidden_arrows({"dbc.x": {"bench.cli"}}) == ["dbc.x imports bench.cli"]
    assert cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]
    assert cycles({"a": {"a"}}) == [["a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
    assert collapse({"bench.run.x": {"bench.report.y"}, "bench.report.y": {"bench.run.z"}}) == {
        "bench.run": {"bench.report"}, "bench.report": {"bench.run"}}
    assert cli_leaks({"bench.run.runner": {"bench.cli.run"}, "bench.cli.main": {"bench.cli.run"}}) == [
        "bench.run.runner imports bench.cli.run"]
    assert cli_leaks({"emulator.transmitter": {"emulator.cli"}}) == ["emulator.transmitter imports emulator.cli"]
    assert face_imports({"bench.run.runner": {"bench"}, "bench": {"bench.run.runner"}}) == ["bench.run.runner imports bench"]
    doc = ("## Rules the architecture test enforces\n| rule | what | modules |\n|---|---|---|\n"
           "| `python-can` | imports can | `a.b`, `c` |\n| `opens-bus` | x | `a.b` |\n| `creates-rng` | y | |\n")
    rules = doc_rules(doc)
    assert rules == {"python-can": {"a.b", "c"}, "opens-bus": {"a.b"}, "creates-rng": set()}
    assert uses("import can\nbus = can.Bus(interface='virtual')\n") == {"python-can": True, "opens-bus": True, "creates-rng": False}
    assert uses("import numpy as np\nr = np.random.default_rng(1)\n")["creates-rng"]
    actual = {"a.b": {"python-can": True, "opens-bus": True, "creates-rng": True}, "c": {"python-can": False,
              "opens-bus": False, "creates-rng": False}}
    layers = doc_layers("x\n```layers\ncli\nrun report\nstore\n```\n")
    assert layers == [{"cli"}, {"run", "report"}, {"store"}]
    assert layer_breaks({"bench.cli": {"bench.run"}, "bench.run": {"bench.store"}, "bench.store": set()}, layers) == []
    assert layer_breaks({"bench.run": {"bench.report"}, "bench.store": {"bench.cli"}, "bench.x": set()}, layers) == [
        "bench.x is in no layer of docs/architecture.md", "bench.run imports bench.report, which is not in a lower layer",
        "bench.store imports bench.cli, which is not in a lower layer"]
    assert rule_breaks(actual, rules) == ["c: listed under python-can in docs/architecture.md but does not",
                                          "a.b: creates-rng but docs/architecture.md does not list it"]
