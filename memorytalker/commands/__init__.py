"""The subcommands of ``memorytalker`` (infer, export, lipsync, import-release, train, eval, data synth).

One light module per subcommand, each with ``add_arguments(parser)`` (its argparse options) and
``run(args) -> int``. Importing one is cheap: it imports only argparse-level helpers at the top and
its implementation inside ``run()``, so that :mod:`memorytalker.cli` can build the whole parser
without loading torch, and the implementation modules can import at the top.
"""
