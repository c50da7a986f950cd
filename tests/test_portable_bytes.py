"""The same bytes on other CPUs, simulated on this one.

Each case runs ``tests/portable_probe.py`` (short runs of every learner, the statistics and the
portable functions) in a subprocess whose CPU dispatch is changed the way another CPU would change
it, and asks for the digests pinned below:

* ``OPENBLAS_CORETYPE`` — the BLAS kernels of another CPU family (Haswell, SkylakeX, Zen, and
  Nehalem: SSE only);
* ``NPY_DISABLE_CPU_FEATURES`` — numpy's SIMD loops of a CPU without AVX-512, or without AVX2
  and FMA3 (numpy's groups ``X86_V3``, ``X86_V4``, ``AVX512_ICL``, ``AVX512_SPR``);
* ``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,…`` — the C library's ``sin``, ``exp``, ``log``
  … of a CPU without FMA;
* ``NUMBA_CPU_NAME=generic`` — numba's code for a baseline x86-64 (slow: everything compiles).

Each case also checks that its simulation took effect (the probe sees another BLAS kernel set,
other numpy or libm results, or another compile target): a setting this machine ignores would
otherwise pass without testing anything. The pinned digests were recorded on an AMD EPYC
(Zen 4, AVX-512). On the code before the portable arithmetic (D30) the same probe failed: the
BLAS kernels of Haswell or Zen changed every comparator and shield digest, and the C library
without FMA changed step 1, step 2, the Monte Carlo values, the shield, the risk-sensitive
comparator, the winner's GA and the MDP sampler.

``nox -s slow`` also reruns the pinned-bytes tests themselves (``test_same_bytes.py``,
``test_run_loop.py``) under each simulated CPU.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent
ROOT = HERE.parent
NO_AVX512 = "X86_V4 AVX512_ICL AVX512_SPR"
NO_AVX2 = "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"
NO_FMA_LIBM = "glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4,-AVX512F,-AVX512DQ,-AVX_Fast_Unaligned_Load"

#: name → (environment, the probe entries the simulation must change)
CPUS = {
    "openblas-haswell": ({"OPENBLAS_CORETYPE": "Haswell"}, ("blas",)),
    "openblas-skylakex": ({"OPENBLAS_CORETYPE": "SkylakeX"}, ("blas",)),
    "openblas-zen": ({"OPENBLAS_CORETYPE": "Zen"}, ("blas",)),
    "numpy-without-avx512": ({"NPY_DISABLE_CPU_FEATURES": NO_AVX512}, ("numpy_exp_tanh",)),
    "sse-only": (
        {
            "OPENBLAS_CORETYPE": "Nehalem",
            "NPY_DISABLE_CPU_FEATURES": NO_AVX2,
            "GLIBC_TUNABLES": NO_FMA_LIBM,
        },
        ("blas", "numpy_exp_tanh", "libm_sin_exp"),
    ),
    "libm-without-fma": ({"GLIBC_TUNABLES": NO_FMA_LIBM}, ("libm_sin_exp",)),
}
#: run in the default suite (the others in `nox -s slow`)
DEFAULT = ("openblas-haswell", "numpy-without-avx512", "sse-only")

PINNED = {
    "evolution-full-cma": "e6141686d1df075b",
    "evolution-random": "d4b7d87c117df20d",
    "evolution-sep-cma": "42a9b83b74fd6a29",
    "evolution-winner": "1ef49b5f5fc11407",
    "mc": "5f8565bf906a8cf2",
    "portable": "7674b97636ec07a0",
    "risk-sensitive": "1b086b5db5d978fa",
    "sampled-mdp": "00ad578caeafa7a5",
    "shield-envelope": "9bc249077ce73434",
    "shield-safety": "7fa50eecf9d10bbc",
    "stats": "4d24d3fb1e657dd8",
    "step1": "dd2a7fe9a253aff3",
    "step2-literal": "e2e013cc5908936c",
    "step2-variant": "4fd8f1e431f4e5ab",
}


def run_probe(env_changes: dict, out: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE",)}
    env.update(env_changes)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    done = subprocess.run(
        [sys.executable, str(HERE / "portable_probe.py"), str(out)],
        env=env, capture_output=True, text=True, timeout=1800, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> dict:
    return run_probe({}, tmp_path_factory.mktemp("host"))


def _check(name: str, host: dict, tmp_path: Path, env_changes: dict | None = None) -> None:
    env, changes = CPUS[name]
    got = run_probe({**env, **(env_changes or {})}, tmp_path)
    unchanged = [k for k in changes if got["probe"][k] == host["probe"][k]]
    if unchanged:
        pytest.skip(f"this machine does not simulate {name}: {unchanged} did not change")
    assert got["digests"] == PINNED, f"{name}: other bytes than the pinned ones"


def test_this_machine_gives_the_pinned_digests(host):
    assert host["digests"] == PINNED


@pytest.mark.parametrize("name", DEFAULT)
def test_a_simulated_cpu_gives_the_pinned_digests(name, host, tmp_path):
    _check(name, host, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in CPUS if n not in DEFAULT])
def test_every_other_simulated_cpu_gives_the_pinned_digests(name, host, tmp_path):
    _check(name, host, tmp_path)


@pytest.mark.slow
def test_numba_code_for_a_baseline_x86_64_gives_the_pinned_digests(tmp_path):
    """numba compiles for this CPU (AVX-512 here); for the oldest x86-64 it cannot use them."""
    got = run_probe(
        {"NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(tmp_path / "numba")}, tmp_path / "out"
    )
    assert got["probe"]["numba_cpu"] == "generic"
    assert got["digests"] == PINNED


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CPUS))
def test_the_pinned_bytes_tests_pass_on_a_simulated_cpu(name):
    env = {**os.environ, **CPUS[name][0]}
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "not slow",
         str(HERE / "test_same_bytes.py"), str(HERE / "test_run_loop.py")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=3600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:]
