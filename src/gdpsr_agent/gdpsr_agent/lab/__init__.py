"""Experiments on the learning core (``python -m gdpsr_agent.lab.<name>``).

The experiment registry and runner, presets reproducing the paper's figures, rivals, experts,
plots and the speed benchmarks; ``scripts/experiment``, ``scripts/bench`` and
``scripts/relearn`` run them. See the package docstring for the layers.
"""
