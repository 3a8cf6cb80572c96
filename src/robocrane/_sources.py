"""The package's modules as numba's cache stamp sees them, read statically with :mod:`ast`.

For each module: whether it defines compiled code (a decorator or a call of numba's
compile API, or of the package's own ``_jit.kernel``), which of the package's modules
it imports (``import P.x``, ``from P.x import …``, relative and function-level imports;
not those under ``if TYPE_CHECKING:``, which never run), and a digest of its *code*
(the syntax tree without docstrings and positions, so comments, docstrings and layout
do not count). :func:`read_sources` keeps what it found in an index file keyed by each
file's size and mtime, so an unchanged tree costs one ``stat`` per file.

Used by :mod:`robocrane._numba_cache`; imports nothing of robocrane.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

INDEX_SCHEMA = 1
"""Version of the index file's layout and of what a scan records."""

COMPILE_APIS = frozenset({
    "jit", "njit", "vectorize", "guvectorize", "cfunc", "stencil", "generated_jit",
    "jit_module", "jitclass", "intrinsic", "overload", "overload_method",
    "overload_attribute", "overload_classmethod", "register_jitable", "lower_builtin",
    "lower_getattr", "lower_cast", "lower_constant",
})
"""numba's names that define compiled code (as a decorator or a call)."""

LOCAL_COMPILE_APIS = ("_jit.kernel",)
"""The package's own decorators of compiled code (``module.name`` in the package)."""


@dataclass(frozen=True)
class ModuleScan:
    """What :func:`scan_source` found in one module."""

    compiled: bool
    """It defines compiled code."""
    imports: tuple[str, ...]
    """The package-internal modules it imports (sorted)."""
    code: str
    """sha256 of its code: the syntax tree without docstrings or positions, so an edit
    of a comment, a docstring or the layout does not change it."""


class _NoDocstrings(ast.NodeTransformer):
    """Drops string-constant statements (docstrings; no-ops wherever they stand)."""

    def visit_Expr(self, node: ast.Expr) -> ast.AST | None:
        if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            return None
        return self.generic_visit(node)


def code_digest(tree: ast.AST) -> str:
    """sha256 of a syntax tree's code (see :attr:`ModuleScan.code`; the tree is changed)."""
    return hashlib.sha256(ast.dump(_NoDocstrings().visit(tree)).encode()).hexdigest()


def module_files(root: Path, package: str) -> dict[str, Path]:
    """Every module of the package under ``root``, by dotted name (packages by their
    ``__init__.py``)."""
    out: dict[str, Path] = {}
    stack = [(root, package)]
    while stack:
        folder, prefix = stack.pop()
        try:
            entries = list(os.scandir(folder))
        except OSError:
            continue
        for e in entries:
            if e.is_dir(follow_symlinks=False):
                if e.name.isidentifier() and os.path.isfile(os.path.join(e.path, "__init__.py")):
                    stack.append((Path(e.path), f"{prefix}.{e.name}"))
            elif e.name.endswith(".py"):
                stem = e.name[:-3]
                if stem == "__init__":
                    out[prefix] = Path(e.path)
                elif stem.isidentifier():
                    out[f"{prefix}.{stem}"] = Path(e.path)
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return ((isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
            or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def _walk(tree: ast.AST) -> Iterable[ast.AST]:
    """``ast.walk`` without the bodies of ``if TYPE_CHECKING:`` (their ``else`` kept)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
        else:
            stack.extend(ast.iter_child_nodes(node))


def scan_source(text: bytes, module: str, is_package: bool, known: Iterable[str],
                package: str) -> ModuleScan:
    """The package-internal imports of a module's source and whether it defines
    compiled code.

    ``from P import n`` imports ``P.n`` when that is a module of the package, else
    ``P`` (the name comes from its namespace); ``import P.Q`` imports ``P.Q``.
    """
    names = set(known)
    tree = ast.parse(text)
    here = module if is_package else module.rpartition(".")[0]
    imports: set[str] = set()
    bound: dict[str, str] = {}  # local name -> "module.attr" or "module"

    def resolve(name: str) -> str | None:
        while name and name not in names:
            name = name.rpartition(".")[0]
        return name or None

    for node in _walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                bound[a.asname or a.name.partition(".")[0]] = (
                    a.name if a.asname else a.name.partition(".")[0])
                if a.name == package or a.name.startswith(package + "."):
                    hit = resolve(a.name)
                    if hit:
                        imports.add(hit)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = here.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                src = f"{base}.{node.module}" if node.module else base
            else:
                src = node.module or ""
            for a in node.names:
                bound[a.asname or a.name] = f"{src}.{a.name}"
            if src == package or src.startswith(package + "."):
                for a in node.names:
                    sub = f"{src}.{a.name}"
                    hit = sub if sub in names else resolve(src)
                    if hit:
                        imports.add(hit)
    imports.discard(module)

    def dotted(node: ast.AST) -> str | None:
        if isinstance(node, ast.Name):
            return bound.get(node.id, node.id)
        if isinstance(node, ast.Attribute):
            head = dotted(node.value)
            return None if head is None else f"{head}.{node.attr}"
        if isinstance(node, ast.Call):
            return dotted(node.func)  # njit(cache=True)(f), kernel(...)
        return None

    def compiles(node: ast.AST) -> bool:
        full = dotted(node)
        if full is None:
            return False
        mod, _, attr = full.rpartition(".")
        return ((attr in COMPILE_APIS and (mod == "numba" or mod.startswith("numba.")))
                or any(full == f"{package}.{name}" for name in LOCAL_COMPILE_APIS))

    compiled = False
    for node in _walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            if any(compiles(d) for d in node.decorator_list):
                compiled = True
                break
        elif isinstance(node, ast.Call) and compiles(node.func):
            compiled = True
            break
    return ModuleScan(compiled, tuple(sorted(imports)), code_digest(tree))


@dataclass
class Sources:
    """The package's modules as the stamp sees them."""

    files: dict[str, Path]
    """Module name -> file."""
    digests: dict[str, str]
    """Module name -> sha256 of its source file."""
    scans: dict[str, ModuleScan]
    stats: dict[str, tuple[int, int]] = field(default_factory=dict)
    """Module name -> (size, mtime_ns) when it was read."""

    @property
    def compiled(self) -> list[str]:
        """The modules that define compiled code."""
        return sorted(m for m, s in self.scans.items() if s.compiled)

    def closure(self, modules: Iterable[str]) -> list[str]:
        """``modules`` and everything they import, transitively."""
        seen: set[str] = set()
        todo = [m for m in modules if m in self.scans]
        while todo:
            m = todo.pop()
            if m in seen:
                continue
            seen.add(m)
            todo.extend(i for i in self.scans[m].imports if i not in seen and i in self.scans)
        return sorted(seen)

    def digest(self) -> str:
        """sha256 over the names and code (:attr:`ModuleScan.code`) of the compiled
        modules' closure."""
        h = hashlib.sha256()
        for m in self.closure(self.compiled):
            h.update(f"{m}\0{self.scans[m].code}\n".encode())
        return h.hexdigest()


def read_sources(root: Path, package: str, index: Path | None = None) -> Sources:
    """Scan the package under ``root``; with ``index``, reuse what an earlier scan of
    unchanged files (same size and mtime, or same contents) found, and record this one."""
    files = module_files(root, package)
    old: dict[str, Any] = {}
    if index is not None:
        try:
            data = json.loads(index.read_text())
            if data.get("schema") == INDEX_SCHEMA and data.get("root") == str(root):
                old = data["modules"]
        except (OSError, ValueError, KeyError, TypeError):
            old = {}
    digests: dict[str, str] = {}
    scans: dict[str, ModuleScan] = {}
    stats: dict[str, tuple[int, int]] = {}
    record: dict[str, Any] = {}
    changed = set(old) != set(files)
    for mod, path in list(files.items()):
        try:
            st = path.stat()
            prev = old.get(mod)
            if prev is not None and prev[0] == st.st_size and prev[1] == st.st_mtime_ns:
                digest, scan = prev[2], ModuleScan(prev[3], tuple(prev[4]), prev[5])
            else:
                text = path.read_bytes()
                digest = hashlib.sha256(text).hexdigest()
                if prev is not None and prev[2] == digest:  # touched, not changed
                    scan = ModuleScan(prev[3], tuple(prev[4]), prev[5])
                else:
                    try:
                        scan = scan_source(text, mod, path.name == "__init__.py", files, package)
                    except (SyntaxError, ValueError):  # not importable: no compiled code
                        scan = ModuleScan(False, (), digest)
                changed = True
        except OSError:  # removed while we looked (a checkout in progress)
            del files[mod]
            changed = True
            continue
        stats[mod] = (st.st_size, st.st_mtime_ns)
        digests[mod] = digest
        scans[mod] = scan
        record[mod] = [st.st_size, st.st_mtime_ns, digest, scan.compiled, list(scan.imports),
                       scan.code]
    if index is not None and changed:
        write_atomic(index, json.dumps({"schema": INDEX_SCHEMA, "root": str(root),
                                         "modules": record}))
    return Sources(files, digests, scans, stats)


def write_atomic(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` in one step (readers see the old or the new file);
    silently nothing where it cannot be written."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(path)
    except OSError:
        pass  # an unwritable cache: nothing is remembered, nothing breaks
