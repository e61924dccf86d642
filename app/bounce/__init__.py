"""The bouncing controller: blocks of thesis figures 3.4 and 4.3, wired in ``bouncer``.

- ``impacts``: impact detection (threshold, onset, padding, baseline, merged bounces)
- ``estimator``: backward and forward estimation, COR filter; ``ballistics``: flight
  closed forms (drag optional)
- ``reference``, ``law``: 1D reference velocity and control law; ``law3d``: sideways
  reference, the impact law inverted with the tilt limit, landing references
- ``trajectory``: checked, saturated jerk-limited platform plans; the thesis's profile
- ``bouncer``: :class:`~app.bounce.bouncer.Bouncer` and its parameters and events
"""
