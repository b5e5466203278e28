"""ament_python package setup (as `ros2 pkg create --build-type ament_python` lays it out).

`colcon build` installs the executables into lib/flight_state_estimator/ (setup.cfg), where
`ros2 run flight_state_estimator estimator` (and `... replay`) finds them; `pip install .` puts `fse`,
`estimator` and `replay` on PATH and pulls ROS 2 Jazzy (rclpy, message packages) from PyPI. Shipped
configs go to share/flight_state_estimator/config, the launch files to share/flight_state_estimator/launch
(`ros2 launch flight_state_estimator estimator.launch.py`).

install_requires are ranges whose lower bounds are what Ubuntu Noble (ROS 2 Jazzy's platform) ships,
tested in a venv of exactly those versions (test_packaging: requirements-lowest.txt); lz4's lowest with
CPython 3.11 wheels is 4.1.0 (Noble's 4.0.2 has none).
"""

from glob import glob

from setuptools import find_packages, setup

package_name = 'flight_state_estimator'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={package_name: ['py.typed']},  # PEP 561: the package's type hints are for its users too
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    python_requires='>=3.10',
    install_requires=[
        'setuptools',
        'ros-jazzy-rclpy[fastrtps]>=7.1.6,<8',  # Jazzy (its PyPI wheels; apt: rosdep keys in package.xml)
        'ros-jazzy-common-interfaces>=5.3.6,<6',
        'rosbags>=0.11.9,<0.12',  # the bulk mcap writer matches its files byte for byte (a test compares)
        # imported directly by the bulk mcap storage (bagio/mcap_bulk.py); rosbags needs them too
        'lz4>=4.1.0,<5',  # lz4-compressed mcap input only
        'ruamel.yaml>=0.17.21,<0.20',
        'backports.zstd>=1.0.0,<2; python_version < "3.14"',  # zstd chunks, written by default
        'numpy>=1.26.4,<3',
        'scipy>=1.11.4,<2',
        'pyyaml>=6.0.1,<7',
        'matplotlib>=3.6.3,<4',  # the flight-test report (fse report); imported only when one is written
        'pymap3d>=3.1.0,<4',  # WGS-84 <-> local ENU (GNSS sources, NavSatFix output); pure Python
        'pyulog>=1.3.0,<2',  # PX4 ULog files (fse import / estimate LOG); PX4's own reader, numpy only
        'pymavlink>=2.4.50,<3',  # ArduPilot DataFlash logs (DFReader); ArduPilot's own reader
    ],
    extras_require={
        # many flights on a Dask cluster and their Parquet table (`fse estimate IN... -o OUTDIR`,
        # `fse fleet report`); a single-flight user needs none of it. dask pulls fsspec (URL inputs).
        # The lower bounds are the oldest versions the fleet tests were run with; calendar-versioned
        # dask has no major version to cap.
        'fleet': ['dask>=2024.12.1', 'distributed>=2024.12.1', 'pyarrow>=17,<27', 'fsspec>=2024.6'],
        # fse export --format parquet; a 40-55 MB binary wheel that only this command needs
        'parquet': ['pyarrow>=14.0.2,<27'],
    },
    zip_safe=True,
    maintainer='flight_state_estimator maintainers',
    maintainer_email='maintainers@flight-state-estimator.invalid',
    description='Post-flight estimation of aircraft states, instrument errors and winds '
                '(quasi-linearization) on ROS 2 bags.',
    license='Apache-2.0',
    license_files=['LICENSE'],
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'estimator = flight_state_estimator.node:main',
            'fse = flight_state_estimator.cli:main',
            'replay = flight_state_estimator.replay:main',
        ],
    },
)
