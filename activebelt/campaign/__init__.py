"""Campaigns: many ordinary ``activebelt simulate`` runs over sampled factors, on dask.distributed.

``spec`` reads and checks a campaign file (TOML), ``sampling`` turns its factors into cases (full
grid, random, Sobol/Saltelli), ``cases`` makes each case's command line and key, ``store`` keeps one
record per finished case (resumable), ``runner`` runs the missing cases on a dask cluster,
``results`` and ``report`` write results.parquet, campaign.json, report.md and the plots, and
``sensitivity`` is the design model's sensitivity analysis (open-loop runs against a nominal one).
"""
