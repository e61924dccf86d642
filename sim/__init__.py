"""MuJoCo plants behind the :mod:`app.plant` contract.

- :mod:`sim.lumped`: the thesis's lumped 1D plant (table 3.1), :class:`LumpedPlant1D`.
- :mod:`sim.lumped2d`: the thesis's lumped 2D plant (table 4.1), :class:`LumpedPlant2D`.
- ``models/``: their MJCF templates.
"""
