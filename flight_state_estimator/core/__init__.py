"""The estimator core: numpy / scipy only, no ROS (a test checks the imports).

Data flows one way: ``records.FlightRecord`` (ROS frames) -> ``problem`` (paper axes) ->
``estimator`` (paper Eq. 17: ``single`` or ``segments``) -> ``results.Estimate`` (its typed
``summary.FitSummary``) -> ``records.OutputSeries`` (ROS frames).
"""

from .estimator import estimate
from .options import EstimatorOptions
from .records import FlightRecord, OutputSeries
from .results import Estimate, format_parameter_table

__all__ = [
    'Estimate',
    'EstimatorOptions',
    'FlightRecord',
    'OutputSeries',
    'estimate',
    'format_parameter_table',
]
