"""Calibration: lab-data readers, the fit (parameter space, measured paths as programs,
residuals, optimisers, standard errors, scores), the calibration job (recipes, the
embedded demo) and the report (``fit.json``, figures, ``report.html``).
"""

from ._evaluate import Evaluation as Evaluation, scores as scores, simulate_test as simulate_test
from ._fit import FitResult as FitResult, evaluate_fit as evaluate_fit, fit as fit, prediction as prediction
from ._programs import prepare_tests as prepare_tests
from ._residuals import residuals as residuals
from ._labdata import (
    DataWarning as DataWarning,
    LabTest as LabTest,
    load_kfs as load_kfs,
    read_csv_tests as read_csv_tests,
    read_kfs as read_kfs,
    read_kfs_dir as read_kfs_dir,
)
from ._residuals import model_at as model_at
from ._recipe import Recipe as Recipe, load_recipe as load_recipe
from ._report import write_report as write_report
from ._settings import FitSettings as FitSettings

# granjax's own packages use these through this package (not re-exported by granjax)
from ._demo import demo_recipe as demo_recipe
from ._init import write_recipe as write_recipe
from ._inspect import inspection as inspection, plot_raw as plot_raw
from ._job import run as run
from ._lab_csv import SIGNED as SIGNED
from ._recipe import (
    format_of as format_of,
    load_tests as load_tests,
    parse_comparison as parse_comparison,
    parse_recipe as parse_recipe,
)
from ._uncertainty import UNCERTAINTY_METHODS as UNCERTAINTY_METHODS
