"""The client package as a user installs it: `pip install proto/python` into a fresh virtual
environment (its own build, isolated, from PyPI), `import skillctl`, then the wave example
streaming to a running service with that environment's Python."""

from __future__ import annotations

import subprocess
import sys
import venv
from pathlib import Path

import pytest

import paths


@pytest.fixture(scope="module")
def fresh_venv(tmp_path_factory) -> Path:
    """A new environment with `skillctl` installed from the repository, as the README says."""
    root = tmp_path_factory.mktemp("fresh-venv")
    venv.EnvBuilder(with_pip=True).create(root)
    python = root / "bin" / "python"
    install = subprocess.run(
        [str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
         str(paths.REPO / "proto" / "python")],
        capture_output=True, text=True, timeout=540,
    )
    print(install.stdout, install.stderr)
    assert install.returncode == 0, "pip install proto/python failed"
    return python


@pytest.mark.timeout(600)
def test_pip_install_gives_a_typed_client_with_its_compiled_schema(fresh_venv):
    probe = subprocess.run(
        [str(fresh_venv), "-c",
         "import pathlib, skillctl; pb = skillctl.schema(); "
         "pkg = pathlib.Path(skillctl.__file__).parent; "
         "print(pb.JointPlan.DESCRIPTOR.full_name, skillctl.RobotKeys('lwr').stream('joint_plan'), "
         "(pkg / 'py.typed').exists(), (pkg / 'skillctl_pb2.pyi').exists(), pkg)"],
        capture_output=True, text=True, timeout=60,
    )
    print(probe.stdout, probe.stderr)
    assert probe.returncode == 0
    *found, where = probe.stdout.split()
    assert found == ["skillctl.v1.JointPlan", "skillctl/lwr/joint_plan", "True", "True"]
    # The installed package is not the repository's source folder.
    assert "site-packages" in where, where


@pytest.mark.timeout(600)
def test_the_installed_package_runs_the_wave_example(fresh_venv, system):
    script = paths.REPO / "examples" / "python" / "wave.py"
    run = subprocess.run(
        [str(fresh_venv), str(script), "--connect", system.endpoint, "--seconds", "5"],
        capture_output=True, text=True, timeout=60,
    )
    print(run.stdout, run.stderr)
    assert run.returncode == 0
    lines = run.stdout.splitlines()
    assert lines[0].startswith(f"service alive at {system.endpoint}")
    assert any(" s  shared " in line for line in lines), "the status never read shared"
    assert lines[-1].startswith("final  hold")
    assert sys.executable != str(fresh_venv)


def test_the_client_type_checks():
    """`mypy -p skillctl` on the installed package (its code and the generated stubs) is clean."""
    run = subprocess.run([sys.executable, "-m", "mypy", "--cache-dir=/dev/null", "-p", "skillctl"],
                         capture_output=True, text=True, timeout=300, cwd=paths.REPO / "tests")
    print(run.stdout, run.stderr)
    assert run.returncode == 0
