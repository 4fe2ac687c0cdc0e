"""Kermitbot's packages beyond the three of the stack (``agent``, ``app``, ``analysis``), each a
layer of its own (``docs/architecture.md`` draws them; ``tests/test_layers.py`` checks them):

- ``kermitbot.study``: the study's records and rules without a web server: the schema, the
  database, experiments, survey, languages, the keys a participant presses, the rows a run
  writes, balanced assignment.
- ``kermitbot.simulation``: simulated studies in-process: sessions on every core, simulated
  participants written to the database as a live study would write them.
- ``kermitbot.clients``: Python clients of the live protocol: bots and the load generator.
- ``kermitbot.harness``: a live server in a thread, a TCP proxy, a latency client and the
  browser drivers that the tests, the benchmarks and the screenshots share.
- ``kermitbot.cli``: the ``kermitbot`` and ``analysis`` command lines, above everything.
"""
