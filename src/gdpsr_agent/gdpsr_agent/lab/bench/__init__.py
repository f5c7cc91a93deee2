"""Speed benchmarks of ``scripts/bench`` (``python -m gdpsr_agent.lab.bench``).

One module per section (``fqi``, ``brand``, ``ros``, ``fig2``, ``memory``, ``peer``,
``profile``), each holding its measurement (``bench_*``: a dict of numbers, which the script
saves in ``bench.json``) and its ``report``: that section's markdown from those numbers; the
sections with a line in the summary table also give ``summary_rows``. ``svd_stream`` holds the
Brand section's SVD streams, ``common`` the helpers the sections share, ``report`` assembles
``BENCHMARKS.md`` from the sections' reports, and ``__main__`` is the command line (its
docstring describes every section).
"""
