"""Build hook: the package is pure Python; the hot modules are also compiled with mypyc.

Everything else is in pyproject.toml. The compiled build is the default, and it cannot
fail silently:

* ``HGS_PURE_PYTHON=1`` (at build time) skips it, and the build says so;
* where mypyc cannot be imported at all (it is a build requirement, so only an install
  that bypasses the build requirements), the install goes on pure Python and says so;
* when mypyc is there and the compile fails (a type error, a C compiler error, a module
  left unbuilt), the install **fails** with the compiler's message: a build that would run
  several times slower is never installed in its place;
* after a successful build, ``hgs_runtime/_compiled.json`` records the hash of every
  compiled source; at import :mod:`hgs_runtime._accel` uses the compiled modules only while
  the ``.py`` files still match it (an edited source falls back to pure Python, with a warning).

In an editable install the extension modules are built in place (next to the ``.py`` files,
ignored by git); a later build whose sources match the recorded hashes is skipped.

The shipped ``config/`` and ``dbc/`` folders go into a wheel as ``hgs_runtime/_shipped/config``
and ``hgs_runtime/_shipped/dbc`` (:class:`BuildPy`), so an installed ``hgs`` finds its defaults
without a checkout; an editable install reads them from the checkout. They are copied here,
not mapped as packages in ``pyproject.toml``: a package mapped from another folder makes
setuptools install an editable checkout through an import finder, and say so in a notice at
every set-up, where the checkout's root on ``sys.path`` (a ``.pth`` file) does the same job.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
PKG = ROOT / "hgs_runtime"


def _compiled_modules() -> tuple[str, ...]:
    """COMPILED_MODULES of hgs_runtime/_accel.py (read, not imported: the package needs its dependencies)."""
    tree = ast.parse((PKG / "_accel.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "COMPILED_MODULES" for t in node.targets):
            return tuple(ast.literal_eval(node.value))
    raise RuntimeError("COMPILED_MODULES not found in hgs_runtime/_accel.py")


MODULES = _compiled_modules()
SOURCES = [f"hgs_runtime/{m.replace('.', '/')}.py" for m in MODULES]


SHIPPED = ("config", "dbc")  # folders of the checkout installed as hgs_runtime/_shipped/<folder>


def shipped_files() -> list[tuple[str, str]]:
    """(source, destination below the package) of every file of the shipped folders."""
    out = []
    for top in SHIPPED:
        for f in sorted((ROOT / top).rglob("*")):
            rel = f.relative_to(ROOT)
            if f.is_file() and "__pycache__" not in rel.parts:
                out.append((str(rel), str(Path("_shipped", rel))))
    return out


def _describe_toolchain(tools: object) -> str:
    if not isinstance(tools, dict):
        return "no toolchain recorded"
    return (f"mypyc {tools.get('mypy', '?')}, setuptools {tools.get('setuptools', '?')}, "
            f"{tools.get('cc', '?')}, Python {str(tools.get('python', '?')).split()[0]}")


def _note(msg: str) -> None:
    print(f"hgs_runtime build: {msg}", file=sys.stderr, flush=True)


def _hashes() -> dict[str, str]:
    return {m: hashlib.sha256((ROOT / s).read_bytes()).hexdigest() for m, s in zip(MODULES, SOURCES)}


def _c_compiler() -> str:
    """The C compiler the extensions are built with, as its ``--version`` names it (first line)."""
    import shlex
    import subprocess
    import sysconfig

    cc = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    try:
        out = subprocess.run([shlex.split(cc)[0], "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError, IndexError):
        return f"{cc} (version unknown)"
    return out.splitlines()[0].strip() if out.strip() else f"{cc} (version unknown)"


def toolchain() -> dict[str, str]:
    """What builds the compiled modules: mypy/mypyc, setuptools, the C compiler and Python.

    Recorded in the build record; an in-place build made by another toolchain is rebuilt."""
    import mypy.version
    import setuptools

    return {"mypy": mypy.version.__version__, "setuptools": setuptools.__version__, "cc": _c_compiler(),
            "python": sys.version}


def _fresh_inplace_build() -> bool:
    """Extension modules for every source next to it, built from these very sources by this toolchain."""
    import importlib.machinery

    try:
        info = json.loads((PKG / "_compiled.json").read_text())
    except (OSError, ValueError):
        return False
    if info.get("sources") != _hashes() or info.get("python") != sys.version:
        return False
    built_by = info.get("toolchain")
    if built_by != toolchain():
        _note(f"the compiled modules in the tree were built by another toolchain "
              f"({_describe_toolchain(built_by)}; now {_describe_toolchain(toolchain())}): rebuilding")
        return False
    native = info.get("native")
    if not native or not any((ROOT / f"{native}{x}").exists() for x in importlib.machinery.EXTENSION_SUFFIXES):
        return False
    for s in SOURCES:
        base = (ROOT / s).with_suffix("")
        if not any(base.with_name(base.name + x).exists() for x in importlib.machinery.EXTENSION_SUFFIXES):
            return False
    return True


class BuildPy(build_py):
    """build_py that also copies the shipped folders into the package (not in an editable
    install, which reads them from the checkout)."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:
            return
        for src, dst in shipped_files():
            target = Path(self.build_lib, "hgs_runtime", dst)
            self.mkpath(str(target.parent))
            self.copy_file(str(ROOT / src), str(target))

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:  # type: ignore[override]
        extra = [] if self.editable_mode else [str(Path(self.build_lib, "hgs_runtime", d)) for _, d in shipped_files()]
        return [*super().get_outputs(include_bytecode), *extra]


class BuildExt(build_ext):
    """build_ext that never fails the install and records what it compiled."""

    def finalize_options(self) -> None:
        # mypyc runs here, not when setup.py is read: pip reads it for metadata several times
        if not getattr(self.distribution, "_hgs_mypyc_done", False):
            self.distribution._hgs_mypyc_done = True  # type: ignore[attr-defined]
            self.distribution.ext_modules = ext_modules(self.distribution)
        super().finalize_options()

    def run(self) -> None:
        # the package's own folder (in place or in the build tree): where a module right below it goes
        info_path = Path(self.get_ext_fullpath("hgs_runtime._codecs")).parent / "_compiled.json"
        if not self.extensions:
            pure = getattr(self.distribution, "_hgs_pure_reason", None)
            if pure is not None:  # say why in the build record, so nothing mistakes it for a failed build
                info_path.write_text(json.dumps({"variant": "pure", "reason": pure}, indent=1) + "\n")
            return
        info_path.unlink(missing_ok=True)  # no record while the extension modules may be half-built
        super().run()  # a C compiler error fails the install (HGS_PURE_PYTHON=1 installs pure Python)
        unbuilt = [ext.name for ext in self.extensions if not Path(self.get_ext_fullpath(ext.name)).exists()]
        if unbuilt:
            raise SystemExit(f"hgs_runtime build: extension modules not built: {', '.join(unbuilt)} "
                             "(HGS_PURE_PYTHON=1 installs pure Python)")
        # mypyc's shared library is a top-level module beside the package; an editable
        # install's import finder does not map it, so hgs_runtime/_accel.py loads it by path
        native = [ext.name for ext in self.extensions if ext.name.endswith("__mypyc")]
        tools = toolchain()
        info_path.write_text(json.dumps({"variant": "compiled", "sources": _hashes(), "python": sys.version,
                                         "mypy": tools["mypy"], "toolchain": tools,
                                         "native": native[0] if native else None}, indent=1) + "\n")
        _note(f"compiled {len(MODULES)} modules ({_describe_toolchain(tools)})")


def ext_modules(dist) -> list:
    if os.environ.get("HGS_PURE_PYTHON", "") not in ("", "0"):
        _note("HGS_PURE_PYTHON is set: pure Python, nothing compiled")
        dist._hgs_pure_reason = "HGS_PURE_PYTHON=1 at build time"
        return []
    if _fresh_inplace_build():
        _note("the compiled modules in the tree match the sources: not rebuilt")
        return []
    try:
        from mypyc.build import mypycify
    except ImportError as e:
        _note(f"mypyc is not available ({e}): installing PURE PYTHON, several times slower per step; "
              "install mypy (a build requirement) and re-run tools/setup for the compiled build")
        dist._hgs_pure_reason = f"mypyc not available at build time ({e})"
        return []
    try:
        return mypycify(["--ignore-missing-imports", "--follow-imports=silent", *SOURCES],
                        opt_level="3", debug_level="0")
    except SystemExit as e:  # mypy reports type errors (printed above) with SystemExit
        raise SystemExit(f"hgs_runtime build: mypyc could not compile the hot modules (exit {e.code}; its "
                         "messages are above). Fix them, or set HGS_PURE_PYTHON=1 to install pure Python.") from None


# A stand-in, so that setuptools runs build_ext (and tags the wheel for this platform);
# BuildExt replaces it with mypyc's extensions, or builds nothing (optional: the stand-in
# itself has no sources).
if __name__ == "__main__":  # as the build backend runs it (tests import it for shipped_files)
    setup(ext_modules=[Extension("hgs_runtime._mypyc_standin", sources=[], optional=True)],
          cmdclass={"build_ext": BuildExt, "build_py": BuildPy})
