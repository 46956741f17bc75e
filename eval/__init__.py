"""Evaluation: the detector, the scoring engines, reports, the experiment and the command line.

    detect/      the detector (estimator, model file, curve, projection, statistics, calibration)
    engines/     the SCORES contract and the local and Ray engines
    report/      SCORES + truth -> metrics, summary, terminal / Markdown / HTML, figures
    experiment/  recipes, the paper's experiment, the comparison with baselines, the demo
    baselines/   established detectors, calibrated like trajcheck
    cli/         the `trajcheck` command, one module per command group

Imports run one way: cli -> experiment -> report -> engines -> detect -> trajcheck.model.
The flat module paths of earlier releases (`trajcheck.eval.detector`, `.local_engine`, ...)
still import: `_MOVED` maps each to its new home.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from trajcheck.core.lazy import alias_moved_modules, lazy_exports

if TYPE_CHECKING:
    from trajcheck.eval.detect.estimator import Detector
    from trajcheck.eval.detect.scoring import score_frame
    from trajcheck.eval.engines.local import fit_lake, read_scores, score_lake

# torch loads on first use, so that `trajcheck --help` and light commands start fast.
_LAZY = {
    "Detector": "detect.estimator",
    "fit_lake": "engines.local",
    "read_scores": "engines.local",
    "score_lake": "engines.local",
    "score_frame": "detect.scoring",
}
__getattr__ = lazy_exports(__name__, _LAZY)
__all__ = ["Detector", "fit_lake", "read_scores", "score_frame", "score_lake"]

#: Module paths users imported before eval/ was split by job -> where each lives now.
_MOVED = {
    "calibration": "detect.calibration",
    "curve": "detect.curve",
    "demo": "experiment.demo",
    "detector": "detect.estimator",
    "detector_errors": "errors",
    "detector_io": "detect.model_file",
    "engine_ray": "engines.ray",
    "figures": "report.figures",
    "groups": "detect.groups",
    "local_engine": "engines.local",
    "local_stats": "detect.local_stats",
    "metrics": "report.metrics",
    "projection": "detect.projection",
    "registration": "detect.alignment",
    "scoring": "detect.scoring",
    "cli_compare": "cli.compare",
    "cli_demo": "cli.demo",
    "cli_detect": "cli.detect",
    "cli_ingest": "cli.ingest",
    "cli_report": "cli.report",
    "cli_simulate": "cli.simulate",
    "cli_support": "cli.support",
}


alias_moved_modules(__name__, _MOVED)
