"""Reading what happened: replay of episode logs, evaluation, comparison reports and plots."""
