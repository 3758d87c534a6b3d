"""CasADi's generated C, compiled by the system's C compiler once per problem and cached.

CasADi evaluates an expanded (SX) Function in its own virtual machine, one instruction at a
time. On the MPC benchmark's NLP that is half of every IPOPT solve: the Hessian of the
Lagrangian alone is 35,811 instructions (the smoothed operators differentiated twice through
fifteen samples), evaluated a few times per solve. The same Function as C (``generate``, or an
nlpsol's ``generate_dependencies``), compiled to a shared library and loaded back (``external``,
or an nlpsol built from the library), computes the same numbers as machine code: the benchmark's
IPOPT solve takes ~40 % less time, the RTI step ~55 % less (docs/benchmarks.md, "Compiled, once
per problem"). do-mpc offers the same path (``MPC.compile_nlp``, gcc -O1).

Compiling is slow: gcc -O1 spends ~30 s on the benchmark NLP's 1.6 MB of C (register allocation
on one long straight-line function); -O2 takes twice as long and ran no faster here; -O0 takes
3 s and gives back a third of the gain. So a library is built once and kept in the cache folder of
sma_lab._cache, named by the digest of its C source, the compiler's identity and the flags: the
same problem on the same machine loads it again in well under a second, any change to the problem (a
weight, the model, the horizon) is another file. The compiler writes to a temporary name that is
renamed only once it succeeded, so an interrupted or failed build leaves nothing that a later run
could load; a Ctrl-C or SIGTERM stops the compiler at once, also inside the MPC's build, which
holds those signals over CasADi's calls (sma_lab._signals.pending). With the cache off the
libraries go to a folder of the process, removed at its exit. Libraries are not evicted (0.05-1
MB each): removing ``compiled/`` from the cache folder costs only the next build's compile.

The compiler: ``$CC`` if set, else ``cc``. Without one, building a compiled solver fails with
:class:`CompilerError` saying so.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from functools import lru_cache
from pathlib import Path

from ._cache import _exclusive, cache_dir
from ._signals import pending

FLAGS = ("-O1", "-fPIC", "-shared")
# a build of more C than this [kB] is announced on stderr before it starts (gcc -O1 here: ~20 s per MB)
ANNOUNCE_KB = 200


class CompilerError(ValueError):
    """No C compiler, or the compiler failed on CasADi's code (one line: which and why)."""


def compiler() -> str | None:
    """The C compiler's path: ``$CC`` if set (a name on PATH or a path), else ``cc``; None if absent.

    Returns
    -------
    str or None
        The executable.
    """
    cc = os.environ.get("CC", "").strip() or "cc"
    return shutil.which(cc)


@lru_cache(maxsize=8)
def _compiler_identity(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30)
        return f"{cc}|{out.stdout.splitlines()[0] if out.stdout else out.returncode}"
    except (OSError, subprocess.SubprocessError) as e:
        raise CompilerError(f"the C compiler {cc} does not run ({e})") from None


@lru_cache(maxsize=1)
def _private_dir() -> Path:
    folder = Path(tempfile.mkdtemp(prefix="sma-lab-compiled-"))
    atexit.register(shutil.rmtree, folder, True)
    return folder


def _folder() -> Path:
    base = cache_dir()
    if base is None:
        return _private_dir()
    folder = base / "compiled"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return _private_dir()
    # a read-only cache: build for this process only (access() also sees a read-only file system)
    return folder if os.access(folder, os.W_OK | os.X_OK) else _private_dir()


def _build(code_text: str, what: str) -> Path:
    """The shared library of the C code_text: from the cache, or compiled now."""
    cc = compiler()
    if cc is None:
        name = os.environ.get("CC", "").strip() or "cc"
        raise CompilerError(f"{what}: compiled evaluation needs a C compiler, and {name!r} is not on PATH "
                            "(install gcc, or set CC)")
    code = code_text.encode()
    digest = hashlib.sha256(b"\0".join([code, _compiler_identity(cc).encode(),
                                        " ".join(FLAGS).encode()])).hexdigest()[:32]
    folder = _folder()
    lib = folder / f"{digest}.so"
    if lib.exists():
        return lib
    with _exclusive(folder / f"{digest}.lock"), tempfile.TemporaryDirectory(prefix="sma-lab-c-") as tmp:
        # one process compiles while sweep workers asking at once wait, then load its library
        if lib.exists():
            return lib
        src = Path(tmp) / "generated.c"  # the source on disk only for a build
        src.write_bytes(code)
        kb = len(code) / 1024
        if kb > ANNOUNCE_KB:
            print(f"sma-lab: compiling {what} ({kb:.0f} kB of C, once per problem; cached in {folder})",
                  file=sys.stderr, flush=True)
        part = folder / f".{digest}.{os.getpid()}.part"
        t0 = time.perf_counter()
        try:
            rc, err = _compile(cc, src, part, what)
            if rc != 0:
                last = (err.strip().splitlines() or [_status(rc)])[-1]
                raise CompilerError(f"{what}: {Path(cc).name} failed on CasADi's code: {last}")
            os.replace(part, lib)
        finally:
            part.unlink(missing_ok=True)
        _build.last_compile_s = time.perf_counter() - t0
    return lib


_build.last_compile_s = 0.0


def _status(code: int) -> str:
    if code < 0:
        try:
            return f"stopped by {signal.Signals(-code).name}"
        except ValueError:
            return f"stopped by signal {-code}"
    return f"exit status {code}"


def _compile(cc: str, src: Path, part: Path, what: str) -> tuple:
    """Run the compiler; (return code, stderr). A Ctrl-C or SIGTERM stops it at once: raised here,
    or, inside a deferred_signals block (the MPC's build), seen as held (sma_lab._signals.pending)
    and turned into a CompilerError, so the block delivers it without waiting for the compiler."""
    proc = subprocess.Popen([cc, *FLAGS, str(src), "-o", str(part)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        while True:
            try:
                _, err = proc.communicate(timeout=0.1)
                return proc.returncode, err
            except subprocess.TimeoutExpired:
                if pending():
                    raise CompilerError(f"{what}: compilation stopped by a signal") from None
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def last_compile_s() -> float:
    """Seconds the last compilation in this process took (0 until one ran; a cached load is none).

    Returns
    -------
    float
        Wall time of the compiler's run [s].
    """
    return _build.last_compile_s


def _code(functions, prefix: str) -> str:
    """The C of CasADi Functions in one translation unit (what Function.generate and an nlpsol's
    generate_dependencies write, built in memory: they write into the working directory)."""
    import casadi as ca

    gen = ca.CodeGenerator(f"{prefix}.c", {})
    for f in functions:
        gen.add(f)
    return gen.dump()


def compiled_function(fn):
    """The Function fn as compiled machine code (casadi.external of its generated C).

    Parameters
    ----------
    fn : casadi.Function
        An SX or MX Function that CasADi can generate C for.

    Returns
    -------
    casadi.Function
        The same inputs, outputs and numbers, evaluated by the compiled library.
    """
    import casadi as ca

    name = fn.name()
    lib = _build(_code([fn], name), f"the function {name}")
    return ca.external(name, str(lib))


def compiled_nlpsol(name: str, plugin: str, nlp: dict, opts: dict):
    """ca.nlpsol(name, plugin, nlp, opts) with the NLP's functions compiled.

    Parameters
    ----------
    name : str
        The solver's name.
    plugin : str
        The NLP solver ("ipopt").
    nlp : dict
        {"x", "p", "f", "g"} as for casadi.nlpsol.
    opts : dict
        The solver's options (``expand`` is applied before the code is generated).

    Returns
    -------
    casadi.Function
        The solver, its objective, constraints and derivatives evaluated by the compiled library.
    """
    import casadi as ca

    symbolic = ca.nlpsol(name, plugin, nlp, opts)
    # the oracle (objective and constraints) and the derivatives the solver asks for, under the
    # names the solver looks up in a library (nlp_f, nlp_grad_f, nlp_jac_g, nlp_hess_l, ...)
    functions = [symbolic.oracle()] + [symbolic.get_function(n) for n in symbolic.get_function()]
    lib = _build(_code(functions, "nlp"), f"the NLP {name}")
    return ca.nlpsol(name, plugin, str(lib), {k: v for k, v in opts.items() if k != "expand"})
