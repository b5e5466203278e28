"""`fse`: the plain command line (no ROS environment needed, except for `fse replay`).

- ``dispatch``: ``main`` - arguments parsed, logging set up, the command run, errors as one line;
- ``parser``: the arguments of every subcommand (`fse replay`'s are in ``replay_args``, shared with
  the `replay` executable);
- ``commands``: what each subcommand does (``cmd_*``), importing what it needs when it runs;
- ``output``: what `fse estimate` prints at the end (JSON of the fit, the closing line, the exit code).

It starts fast: nothing heavy is imported at `fse --help` (never rclpy; numpy, scipy, rosbags, matplotlib
only inside the command that needs them; a test checks the modules `fse --help` loads).
"""

from .dispatch import main

__all__ = ['main']
