"""Probe-vehicle Kalman-filter estimates of the number of vehicles on a signalized approach.

The ``paper`` model is Aljamal, Abdelghaffar and Rakha (2020) exactly; ``improved`` is this
project's better estimator using the same inputs. Importing this package starts nothing.
"""

from estimation.trips import InputError, Trips, read_trips_csv, write_trips_csv

__all__ = ["InputError", "Trips", "read_trips_csv", "write_trips_csv"]
