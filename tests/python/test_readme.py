# SPDX-License-Identifier: MIT
"""Every example of README.md runs, in a temporary folder that has the
repository's data/ (the README's examples use paths from the repository
root and write their outputs beside them):

- every ```python block, in order, in one namespace (a block goes on from
  the ones above it), with tracebacks at README.md's own lines;
- every `facecap ...` line of the ```sh blocks, through the installed
  `facecap` entry point, in order, in one folder;
- every other ```sh line must be listed in NOT_RUN with the reason, so that
  a new example is either run here or said not to be.

The ```text (the command synopsis), ```json, ```cpp and ```cmake blocks are
not examples to run: the C++ library is used the same way by examples/,
which tools/run_tests.sh builds and runs against the installed package.
"""

import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"

# The ```sh lines this test does not run, and why.
NOT_RUN = {
    "bash tools/setup.sh && .venv/bin/facecap demo --force": (
        "the setup itself; `facecap demo` is run by test_cli.py, from a folder outside the repository"
    ),
    "bash tools/run_tests.sh": "the test command, which runs this test",
    "cmake --install build/release --prefix /opt/facecap --component devel": (
        "tools/run_tests.sh installs the C++ package into a temporary prefix"
    ),
    (
        "cmake -S examples -B build/examples -DCMAKE_PREFIX_PATH=/opt/facecap -DPython_EXECUTABLE=$PWD/.venv/bin/python"
    ): "tools/run_tests.sh builds and runs examples/ against that prefix",
}


def blocks(language: str):
    """(line of the block's first code line, code) of every ```language block."""
    found, code, start = [], None, 0
    for number, line in enumerate(README.read_text(encoding="utf-8").splitlines(), 1):
        if code is None and line.strip() == f"```{language}":
            code, start = [], number + 1
        elif code is not None and line.strip() == "```":
            found.append((start, "\n".join(code) + "\n"))
            code = None
        elif code is not None:
            code.append(line)
    assert code is None, f"README.md:{start}: a ```{language} block is not closed"
    return found


@pytest.fixture()
def readme_folder(tmp_path, monkeypatch):
    (tmp_path / "data").symlink_to(ROOT / "data")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_readme_python_examples_run(readme_folder):
    examples = blocks("python")
    assert len(examples) >= 4, "README.md has lost its Python examples (or this test its way to find them)"
    namespace = {"__name__": "__readme__"}
    for line, code in examples:
        # Padded so that a traceback points at README.md's own line.
        exec(compile("\n" * (line - 1) + code, str(README), "exec"), namespace)
    assert (readme_folder / "damaged.c3d").exists() and (readme_folder / "face.glb").exists()


def test_readme_shell_examples_run_or_say_why_not(readme_folder):
    facecap = Path(sys.executable).parent / "facecap"
    ran = 0
    for start, code in blocks("sh"):
        for line, command in enumerate((c.strip() for c in code.splitlines()), start):
            if not command:
                continue
            words = shlex.split(command, comments=True)
            if words[0] == "facecap":
                r = subprocess.run([str(facecap), *words[1:]], capture_output=True, text=True, timeout=300)
                assert r.returncode == 0, f"README.md:{line}: `{command}` failed:\n{r.stderr}"
                ran += 1
            else:
                assert command in NOT_RUN, (
                    f"README.md:{line}: `{command}` is neither run by this test nor listed in its NOT_RUN"
                )
    assert ran >= 5
    assert (readme_folder / "face" / "animation.glb").exists()
