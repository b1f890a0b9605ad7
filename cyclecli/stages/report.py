"""The ``report`` stage: Table 2, Figures 3-5 and the muscle-level figures from optimisation result folders.

It reads only the result files of the ``optimize`` stage and the targets (docs/design.md section 6,
docs/report.md) and never recomputes physics; :func:`cyclecli.report.build.build_report` does the work.
"""

from __future__ import annotations

import dataclasses

from cyclecli.claim import claims_out_dir
from cyclecli.errors import UserInputError
from cyclecli.report.build import FigureFormat, ReportOutput


@dataclasses.dataclass(frozen=True)
class ReportConfig:
    """Settings of the stage (the options of ``cyclecli report``, keys of a pipeline's ``[report]`` table).

    Attributes
    ----------
    targets : str
        Targets folder of ``cyclecli inverse-dynamics`` (set by the pipeline itself).
    muscle_criterion : str, optional
        Criterion of the muscle-level figures; default J7 if present, else the last one.
    formats : tuple of FigureFormat
        Figure formats; empty: png and pdf.
    """

    targets: str = dataclasses.field(default="", metadata={"path": True})
    muscle_criterion: str | None = None
    formats: tuple[FigureFormat, ...] = ()

    def __post_init__(self):
        bad = [f for f in self.formats if f not in tuple(FigureFormat)]
        if bad:
            raise UserInputError(f"unknown figure format {bad[0]!r}; expected one of "
                                 f"{', '.join(f.value for f in FigureFormat)}", key="formats")


@claims_out_dir
def run_report(inputs, /, *, out_dir, config: ReportConfig) -> ReportOutput:
    """Write the report of the result folders ``inputs`` into ``out_dir``.

    Parameters
    ----------
    inputs : sequence of path-like
        Optimisation result folders (one per criterion).
    out_dir : path-like
    config : ReportConfig

    Returns
    -------
    cyclecli.report.build.ReportOutput
        Table 2, the paths written, the muscle-level criterion and work, the paper's table, the energetics.
    """
    from cyclecli.report.build import build_report

    if not config.targets:
        raise UserInputError("the targets folder is required", key="targets")
    formats = tuple(FigureFormat(f).value for f in config.formats) or tuple(f.value for f in FigureFormat)
    return build_report(list(inputs), config.targets, out_dir, muscle_criterion=config.muscle_criterion,
                        formats=formats)
