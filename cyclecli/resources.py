"""Files shipped inside the package: the sample data, the pipeline files and the example excitations.

In a source checkout ``cyclecli/bundled/sample_data``, ``cyclecli/bundled/pipelines`` and ``cyclecli/bundled/docs``
are symbolic links to the repository's ``sample_data/``, ``pipelines/`` and ``docs/``; building a wheel copies
their content into the package, so a non-editable install (``pip install .``) has them too (``cyclecli
quickstart`` copies them out).
"""

from __future__ import annotations

from pathlib import Path

_BUNDLED = Path(__file__).resolve().parent / "bundled"


def sample_data_dir() -> Path:
    """Folder of the shipped synthetic six-rider sample data (CSV variant; ``c3d/`` holds the C3D variant)."""
    return _BUNDLED / "sample_data"


def pipelines_dir() -> Path:
    """Folder of the shipped pipeline files (``quickstart.toml``, ``neptune_hull_1998.toml``)."""
    return _BUNDLED / "pipelines"


def docs_dir() -> Path:
    """Folder of the documents (``docs/*.md``) that the ``--help`` texts name."""
    return _BUNDLED / "docs"


def example_excitations() -> Path:
    """The example excitation file of the model (``cyclecli simulate --excitations``)."""
    return Path(__file__).resolve().parent / "model" / "data" / "example_excitations.toml"
