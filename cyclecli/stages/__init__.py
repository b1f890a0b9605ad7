"""The study's stages: one module per stage, each ``run_<stage>(inputs, *, out_dir, config) -> result record``.

A stage reads with :mod:`cyclecli.io`, computes with the core (:mod:`cyclecli.processing`, :mod:`cyclecli.inverse`,
:mod:`cyclecli.model`, :mod:`cyclecli.optimize`, :mod:`cyclecli.report`) and writes with :mod:`cyclecli.io`. The
CLI commands, the pipeline and the Python API (:mod:`cyclecli.api`) all call these functions; the configuration
of each is a frozen dataclass whose fields are the stage's command-line options and pipeline keys
(docs/design.md, "Layers").
"""
