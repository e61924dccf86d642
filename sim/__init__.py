"""MuJoCo plants behind the :mod:`app.plant` contract.

- :mod:`sim.lumped`: the thesis's lumped 1D plant (table 3.1), :class:`LumpedPlant1D`;
  its parameters and MJCF in :mod:`sim.lumped_model`, its speed figures in
  :mod:`sim.lumped_bench`.
- :mod:`sim.lumped2d`: the thesis's lumped 2D plant (table 4.1), :class:`LumpedPlant2D`.
- What both lumped plants share: :mod:`sim.lumped_base` (the plant over a prescribed
  middle plate), :mod:`sim.schedule` (its setpoints per tick, pure numpy),
  :mod:`sim.rollout` (the ticks in C, coarse and fine), :mod:`sim.drive` (the
  feedforward drive through the suspension).
- :mod:`sim.hexapod`: the MuJoCo T-Flex with servo and sensors, its model in
  :mod:`sim.hexapod_model`, its servo's reference and feedforward in
  :mod:`sim.hexapod_servo`, its ball in play in :mod:`sim.hexapod_ball`, weights on its
  plate in :mod:`sim.hexapod_loads`.
- ``models/``: the lumped plants' MJCF templates.
"""
