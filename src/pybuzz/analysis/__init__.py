"""Post-flight analysis of the fabric-transport study: deviations from
constant-velocity trajectories, pairwise correlations, study tables, plots
and motion-capture CSV logs."""
from .deviation import (Cooperation, cooperation, correlation_tolerance, detrend,
                        mean_pairwise_correlation, pairwise_correlations, pearson)
from .mocap import FlightLog, flight_cooperation, load_csv, table_from_logs, translation_window, write_csv
from .tables import STUDY_RESULTS, GroupStats, csv_table, group_stats, markdown_table

__all__ = ["Cooperation", "cooperation", "correlation_tolerance", "detrend",
           "mean_pairwise_correlation", "pairwise_correlations", "pearson", "FlightLog",
           "flight_cooperation", "load_csv", "table_from_logs", "translation_window", "write_csv",
           "STUDY_RESULTS", "GroupStats", "csv_table", "group_stats", "markdown_table"]
