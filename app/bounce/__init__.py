"""The bouncing controller: blocks of thesis figures 3.4 and 4.3, wired in ``bouncer``.

- ``params``: the controller's parameters; ``events``: what it reports
- ``impacts``: impact detection (threshold, onset, padding, merged bounces), on the force
  baseline of ``baseline`` (the window's exact mean and noise, the idle scan)
- ``estimator``: backward and forward estimation, COR filter; ``ballistics``: flight
  closed forms (drag optional)
- ``reference``, ``law``: 1D reference velocity and control law; ``law3d``: sideways
  reference, the impact law inverted with the tilt limit, landing references;
  ``compliance``: the platform's tilt under the ball's push, learnt online
- ``trajectory``: checked, saturated jerk-limited platform plans; the thesis's profile
- ``sideways``: the 2D/3D stages of figure 4.3 on vectors
- ``bouncer``: :class:`~app.bounce.bouncer.Bouncer`, the one place the blocks are wired
- ``calibration``: the impulse gain from bounces of known height, online
"""
