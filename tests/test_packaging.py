"""What the package reads at run time travels in the wheel (package data), not only in a checkout.

Building and installing the wheel is `.ci/run`'s smoke step (too slow for the suite); these tests
check the declarations it relies on: every data file inside the packages is matched by a
``[tool.setuptools.package-data]`` pattern, and the zoo configs are found inside the package.
"""

from __future__ import annotations

import glob
import subprocess
from pathlib import Path

import pytest

import embodied_algos

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("embodied_algos", "embodied_envs")


def _package_data() -> dict[str, list[str]]:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]


def _data_files(package: str) -> list[Path]:
    """The package's files that are not Python source: tracked by git where there is a checkout."""
    out = subprocess.run(["git", "ls-files", "--", package], cwd=ROOT, capture_output=True, text=True)
    if out.returncode == 0 and out.stdout.strip():
        files = [ROOT / line for line in out.stdout.splitlines()]
    else:
        files = [p for p in (ROOT / package).rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    return [p for p in files if p.suffix not in (".py", ".pyc") and not p.is_symlink()]


@pytest.mark.parametrize("package", PACKAGES)
def test_every_data_file_is_package_data(package: str) -> None:
    patterns = _package_data().get(package, [])
    declared = {
        (ROOT / package / match).resolve()
        for pattern in patterns
        for match in glob.glob(pattern, root_dir=ROOT / package, recursive=True)
    }
    missing = [str(p.relative_to(ROOT)) for p in _data_files(package) if p.resolve() not in declared]
    assert not missing, f"not in [tool.setuptools.package-data] {package!r}, so not in the wheel: {missing}"


def test_zoo_configs_are_package_data() -> None:
    names = sorted(p.name for p in embodied_algos.ZOO_CONFIGS.glob("*.yml"))
    assert names == ["benchmarl.yml", "edpf_bdr.yml", "residual_sac.yml", "residual_sac_limited.yml", "sac.yml"]
    package_dir = Path(embodied_algos.__file__).resolve().parent
    assert embodied_algos.ZOO_CONFIGS.resolve().parent == package_dir
    assert "zoo_configs/*.yml" in _package_data()["embodied_algos"]


def test_top_level_zoo_configs_is_the_package_folder() -> None:
    """The design's ``zoo_configs/`` at the top of a checkout is the package's folder, not a copy
    that could drift from what a wheel ships."""
    top = ROOT / "zoo_configs"
    if not top.exists():
        pytest.skip("not a source checkout")
    assert top.is_symlink() and top.resolve() == embodied_algos.ZOO_CONFIGS.resolve()
