"""The ``fare-patrol`` sub-commands: argument parsing and ``run()`` only, one module each
(``plan``, ``daemon``, ``sim``, ``demo``, ``monitor``, ``report``), plus ``rig`` (the daemon +
simulator harness the demo, the tests and the benchmarks share). The only modules of
``daemon`` that may import ``sim``."""
