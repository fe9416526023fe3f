# SPDX-License-Identifier: MIT
"""Score the cleaning stages against baselines and peers (the logic behind `facecap evaluate`).

Modules: :mod:`.metrics` (errors and their statistics), :mod:`.peers` (the
library's fill methods, the peers' adapters, the baselines),
:mod:`.protocols` (paper and random gap protocols, labeling, denoising, and
their result dataclasses), :mod:`.report` (Markdown, plots, environment) and
:mod:`.driver` (one take file evaluated into a folder).

Fill methods: library methods are run through ``fill_gaps(take, mesh,
GapFillOptions(method=M))``; a method this build does not know is reported as
"not available in this build". Peers are the PyPI packages ``gapfill`` (0.0.7)
and ``kineticstoolkit`` (0.17), run as they are on the same damaged data; a
peer that is not installed or raises is a row with the error.
"""

from .driver import EvaluationRun, run
from .metrics import (GAP_BINS_S, MAX_LAG_S, UNFILLED_ERROR_MM, bin_label, edge_distortion, edge_lengths,
                      error_stats, gap_bin, gap_runs, lag_curve, rms_error, sample_errors, score_labeling,
                      velocity_lag)
from .peers import (ALL_FILL_METHODS, FILL_ABLATIONS, LIBRARY_FILL_METHODS, METHOD_DESCRIPTIONS, METHOD_GROUPS,
                    OURS_FILL, PEER_FILL_METHODS, FillRun, causal_butterworth, expand_methods, global_mean_filter,
                    import_gapfill, import_ktk, method_kind, naive_label, peer_versions, run_fill)
from .protocols import (LABEL_THRESHOLD_RATIO, NOISE, PAPER_FIRST, PAPER_LAST, PAPER_MARKERS, PROTOCOLS,
                        RANDOM_EVENTS, RANDOM_LENGTH_S, RANDOM_MARKERS, RANDOM_SEPARATION_S, SWAP_S, TASKS,
                        DenoiseEvaluation, DenoiseVariant, LabelEvaluation, MethodScore, PaperFillEvaluation,
                        ProtocolResult, RandomFillEvaluation, denoise_eval, fill_paper, fill_random, label_eval, random_gaps)
from .records import Record, to_jsonable
from .report import (denoise_table_md, environment, fill_bins_md, fill_table_md, fmt, fpct, label_table_md,
                     machine_info, make_plots, md_table, plot_denoise, plot_fill_paper, plot_fill_random, plot_label,
                     plots_unavailable, results_md, status_cell, summary_lines)

__all__ = [
    # results
    "Record", "FillRun", "MethodScore", "PaperFillEvaluation", "RandomFillEvaluation", "LabelEvaluation",
    "DenoiseVariant", "DenoiseEvaluation", "ProtocolResult", "EvaluationRun", "to_jsonable",
    # metrics
    "GAP_BINS_S", "MAX_LAG_S", "UNFILLED_ERROR_MM", "bin_label", "edge_distortion", "edge_lengths", "error_stats",
    "gap_bin", "gap_runs", "lag_curve", "rms_error", "sample_errors", "score_labeling", "velocity_lag",
    # methods
    "ALL_FILL_METHODS", "FILL_ABLATIONS", "LIBRARY_FILL_METHODS", "METHOD_DESCRIPTIONS", "METHOD_GROUPS",
    "OURS_FILL", "PEER_FILL_METHODS", "causal_butterworth", "expand_methods", "global_mean_filter",
    "import_gapfill", "import_ktk", "method_kind", "naive_label", "peer_versions", "run_fill",
    # protocols
    "LABEL_THRESHOLD_RATIO", "NOISE", "PAPER_FIRST", "PAPER_LAST", "PAPER_MARKERS", "PROTOCOLS", "RANDOM_EVENTS",
    "RANDOM_LENGTH_S", "RANDOM_MARKERS", "RANDOM_SEPARATION_S", "SWAP_S", "TASKS", "denoise_eval", "fill_paper",
    "fill_random", "label_eval", "random_gaps",
    # reports and the driver
    "denoise_table_md", "environment", "fill_bins_md", "fill_table_md", "fmt", "fpct", "label_table_md",
    "machine_info", "make_plots", "md_table", "plot_denoise", "plot_fill_paper", "plot_fill_random", "plot_label",
    "plots_unavailable", "results_md", "run", "status_cell", "summary_lines",
]
