"""Build the two C extensions of PyBuzz.

* ``pybuzz._bvm``: the Cython wrapper ``src/pybuzz/_bvm.pyx`` (with the swarm
  hub's loop, ``src/pybuzz/_hubloop.pxi``) and every C file of the virtual
  machine in ``csrc/bvm/`` (globbed, so new files are picked up); only the
  module's init function is exported (``-fvisibility=hidden``);
* ``pybuzz.hub._geometry``: the C kernel of the hub's neighbour search (pure
  C, no VM calls).

Set ``PYBUZZ_SANITIZE=1`` to build with AddressSanitizer and UBSan.
"""
from __future__ import annotations

import glob
import os

from Cython.Build import cythonize
from setuptools import Extension, find_packages, setup

HERE = os.path.dirname(os.path.abspath(__file__))


def _rel(pattern: str) -> list[str]:
    """Paths matching ``pattern`` relative to this file (setuptools wants relative paths)."""
    return sorted(os.path.relpath(p, HERE) for p in glob.glob(os.path.join(HERE, pattern)))


c_sources = _rel("csrc/bvm/*.c")
headers = _rel("csrc/bvm/*.h")

compile_args = ["-std=c11", "-O2", "-Wall", "-Wextra"]
link_args: list[str] = []
if os.environ.get("PYBUZZ_SANITIZE", "") not in ("", "0"):
    san = ["-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-g", "-O1"]
    compile_args += san
    link_args += san

ext = Extension(
    "pybuzz._bvm",
    sources=["src/pybuzz/_bvm.pyx", *c_sources],
    include_dirs=["csrc/bvm"],
    depends=[*headers, "src/pybuzz/_hubloop.pxi", "src/pybuzz/_bvm.pxd",
             "src/pybuzz/cbvm.pxd"],
    extra_compile_args=[*compile_args, "-fvisibility=hidden"],
    extra_link_args=link_args,
)

# The C kernel of the hub's neighbour search (pure C, no VM calls).  No FP
# contraction: its results must match numpy's element-wise arithmetic.
geometry_ext = Extension(
    "pybuzz.hub._geometry",
    sources=["src/pybuzz/hub/_geometry.pyx"],
    extra_compile_args=[*compile_args, "-ffp-contract=off"],
    extra_link_args=link_args,
)

setup(
    # the top-level buzz_scripts/ directory is installed as pybuzz/buzz_scripts/
    packages=[*find_packages("src"), "pybuzz.buzz_scripts"],
    package_dir={"": "src", "pybuzz.buzz_scripts": "buzz_scripts"},
    include_package_data=False,
    package_data={
        "pybuzz": ["py.typed", "stdlib/*.bzz", "*.pyi", "*.pyx", "*.pxd", "*.pxi", "hub/*.pyx"],
        "pybuzz.buzz_scripts": ["*.bzz"],
    },
    ext_modules=cythonize(
        [ext, geometry_ext],
        language_level=3,
        compiler_directives={"embedsignature": True},
    ),
)
