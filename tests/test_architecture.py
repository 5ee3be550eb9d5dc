"""The shape of the code: package layers (import-linter contracts in pyproject.toml) and sizes.

Sizes (CONTRIBUTING.md): realtime_worker/ keeps at most 5 modules at its top level; no
production Python file (realtime_worker/, backend/) over 600 lines and no function over 120;
no frontend JavaScript file over 600 lines and no function over 120.
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_FILE_LINES = 600
MAX_FUNCTION_LINES = 120
MAX_TOP_LEVEL_MODULES = 5

def _production_py() -> list[Path]:
    return sorted(p for d in ("realtime_worker", "backend") for p in (ROOT / d).rglob("*.py"))


def _frontend_js() -> list[Path]:
    return sorted(p for p in (ROOT / "frontend").rglob("*.js") if "vendor" not in p.parts)


def _lines(path: Path) -> int:
    return len(path.read_text(encoding="utf-8").splitlines())


def test_import_linter_contracts_hold() -> None:
    """The layers of pyproject.toml's [tool.importlinter] (import-linter's own report)."""
    lint = Path(sys.executable).with_name("lint-imports")
    cmd = [str(lint)] if lint.exists() else [sys.executable, "-m", "importlinter.cli"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    out = subprocess.run([*cmd, str(ROOT / "pyproject.toml"), "--no-cache"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, f"import-linter:\n{out.stdout}\n{out.stderr}"
    assert "broken" in out.stdout and "0 broken" in out.stdout, out.stdout


def test_realtime_worker_top_level_keeps_at_most_five_modules() -> None:
    modules = sorted(p.name for p in (ROOT / "realtime_worker").glob("*.py"))
    assert len(modules) <= MAX_TOP_LEVEL_MODULES, modules


def test_no_production_python_file_over_600_lines() -> None:
    long = {str(p.relative_to(ROOT)): n for p in _production_py()
            if (n := _lines(p)) > MAX_FILE_LINES}
    assert not long, long


def _py_functions(path: Path) -> Iterator[tuple[str, int]]:
    """(qualified name, length in lines incl. decorators) of every function in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))

    def walk(node: ast.AST, prefix: str) -> Iterator[tuple[str, int]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                start = min([child.lineno] + [d.lineno for d in child.decorator_list])
                end = child.end_lineno or child.lineno
                yield f"{prefix}{child.name}", end - start + 1
                yield from walk(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                yield from walk(child, f"{prefix}{child.name}.")
            else:
                yield from walk(child, prefix)

    yield from walk(tree, "")


def _long_py_functions() -> dict[tuple[str, str], int]:
    return {(str(p.relative_to(ROOT)), name): n for p in _production_py()
            for name, n in _py_functions(p) if n > MAX_FUNCTION_LINES}


def test_no_production_python_function_over_120_lines() -> None:
    long = _long_py_functions()
    assert not long, long


def test_no_frontend_js_file_over_600_lines() -> None:
    long = {str(p.relative_to(ROOT)): n for p in _frontend_js()
            if (n := _lines(p)) > MAX_FILE_LINES}
    assert not long, long


# A function starts at `function name(`, `name(...) {` (a method) or `=> {`; its body ends at
# the brace that closes the one opening it. Strings, template literals and comments are blanked
# first, so braces inside them do not count (a `${...}` in a template is blanked with it).
_JS_START = re.compile(r"\bfunction\b\s*\*?\s*(?P<f>[\w$]*)\s*\(|=>\s*\{|"
                       r"^\s*(?:async\s+)?(?P<m>[\w$]+)\s*\([^;{}\n]*\)\s*\{", re.M)
_JS_BLANK = re.compile(r"//[^\n]*|/\*.*?\*/|`(?:\\.|[^`\\])*`|\"(?:\\.|[^\"\\\n])*\"|"
                       r"'(?:\\.|[^'\\\n])*'", re.S)
_JS_KEYWORDS = {"if", "for", "while", "switch", "catch", "with", "return", "function"}


def _blank_js(src: str) -> str:
    return _JS_BLANK.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), src)


def js_functions(src: str) -> list[tuple[str, int, int]]:
    """(name, first line, length in lines) of every function in JavaScript ``src``."""
    code = _blank_js(src)
    out = []
    for m in _JS_START.finditer(code):
        name = m.group("f") or m.group("m") or "(arrow)"
        if name in _JS_KEYWORDS:
            continue
        open_at = code.find("{", m.end() - 1 if code[m.end() - 1] == "{" else m.end())
        if open_at < 0:
            continue
        depth = 0
        for i in range(open_at, len(code)):
            if code[i] == "{":
                depth += 1
            elif code[i] == "}":
                depth -= 1
                if depth == 0:
                    first = code.count("\n", 0, m.start()) + 1
                    out.append((name, first, code.count("\n", m.start(), i) + 1))
                    break
    return out


def test_js_function_scan_measures_what_it_should() -> None:
    src = ("export async function render(root) {\n  const s = `a {${1}`;\n"
           "  function inner() {\n    return '}';\n  }\n  // }\n  return () => {\n"
           "    x();\n  };\n}\nclass A {\n  method(a, b) {\n    if (a) { b(); }\n  }\n}\n")
    found = {(n, line): length for n, line, length in js_functions(src)}
    assert found == {("render", 1): 10, ("inner", 3): 3, ("(arrow)", 7): 3, ("method", 12): 3}


def _long_js_functions() -> dict[str, int]:
    return {f"{p.relative_to(ROOT)}:{line} {name}": n for p in _frontend_js()
            for name, line, n in js_functions(p.read_text(encoding="utf-8"))
            if n > MAX_FUNCTION_LINES}


def test_no_frontend_js_function_over_120_lines() -> None:
    assert not _long_js_functions(), _long_js_functions()
