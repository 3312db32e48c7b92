"""The benchmark: tiers with a fixed protocol (``conf/experiment/benchmark/``), their runs and the leaderboard
(``python -m pharmapick.benchmark``; :mod:`pharmapick.benchmark.protocol`, :mod:`pharmapick.benchmark.report`)."""
