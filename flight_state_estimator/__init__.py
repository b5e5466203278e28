"""flight_state_estimator: post-flight estimation of aircraft states, instrument errors and winds.

Implements the quasi-linearization (Gauss-Newton) estimator of the NASA flight-test paper on recorded
ROS 2 bags: a ROS-free core (``core``), bag I/O (``bagio``), the ROS node (``node``) and the `fse`
command line (``cli``). Importing this package is cheap: it imports nothing but the version.
"""

__version__ = '0.1.0'
