"""CasADi functions compiled to C once per machine and loaded from a cache.

The generated C code is hashed (with the CasADi version) to name the shared library,
so a changed function gets a new library and an unchanged one loads in milliseconds.
Floating-point contraction is off, so compiled results equal CasADi's virtual machine.
"""

from __future__ import annotations

import hashlib
import logging
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import casadi as ca

logger = logging.getLogger(__name__)


def compile_function(
    function: ca.Function, cache_dir: str | Path, external_options: dict[str, Any] | None = None
) -> ca.Function | None:
    """``function`` as a compiled shared library in ``cache_dir``, built when missing.

    Args:
        function: The CasADi function.
        cache_dir: Directory of the libraries (created).
        external_options: Options of the loaded ``casadi.external`` function.

    Returns:
        The compiled function, or None when no C compiler is installed.

    Raises:
        OSError, subprocess.SubprocessError, RuntimeError: when generating, compiling or
            loading fails.
    """
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        return None
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    name = function.name()
    with tempfile.TemporaryDirectory(dir=cache) as tmp:
        generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        generator.add(function)
        source = Path(generator.generate(tmp + "/"))
        key = hashlib.sha256(source.read_bytes() + ca.__version__.encode()).hexdigest()[:16]  # type: ignore[attr-defined]  # missing from casadi's stubs
        library = cache / f"{name}_{key}.so"
        if not library.exists():
            logger.info("compiling %s to %s (once per machine)", name, library)
            partial = Path(tmp) / library.name
            command = [compiler, "-O2", "-ffp-contract=off", "-fPIC", "-shared", str(source), "-o", str(partial), "-lm"]
            subprocess.run(command, check=True, capture_output=True, timeout=120)
            partial.replace(library)  # atomic: a concurrent build never loads half a file
    return ca.external(name, str(library), external_options or {})
