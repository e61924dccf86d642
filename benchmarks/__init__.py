"""Measurements of the station against its targets: ``python -m benchmarks.NAME``.

Each prints its figure beside a floor measured in the same run (the same station, a
trivial request), because this machine's speed changes from one day to the next.
Everything runs on loopback and ends by itself.
"""
