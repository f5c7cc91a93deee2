"""Command-line tools around the nodes (``python -m gdpsr_agent.tools.<name>``).

The launcher (``scripts/launch``), the demo (``scripts/demo``) and the status viewer
(``scripts/watch``). See the package docstring for the layers.
"""
