"""The one ``hide`` import namespace over the repository's folders (docs/architecture.md, "One namespace").

Everything else is declared in pyproject.toml. The package list is computed here, so that a new
sub-package in any of the folders ships without being listed by hand.
"""

from setuptools import find_packages, setup

FOLDERS = {
    "hide": "hide_registry",
    "hide.agents": "agents",
    "hide.planners": "planners",
    "hide.controllers": "controllers",
    "hide.server": "server",
}
"""Import name -> folder. Nothing else is installed: no top-level ``agents``, ``server``, ... in site-packages."""

setup(
    package_dir=FOLDERS,
    packages=[f"{name}.{sub}" if sub else name for name, folder in FOLDERS.items()
              for sub in ["", *find_packages(folder)]],
)
