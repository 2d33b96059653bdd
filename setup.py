"""Setup script for the wmr_formation_ros ament_python package."""

from glob import glob

from setuptools import find_packages
from setuptools import setup

package_name = 'wmr_formation_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages',
         ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.py'))),
        ('share/' + package_name + '/rviz', sorted(glob('rviz/*.rviz'))),
        ('share/' + package_name + '/foxglove', sorted(glob('foxglove/*.json'))),
    ],
    install_requires=['setuptools', 'numpy', 'pyyaml'],
    extras_require={
        'tools': ['scipy', 'matplotlib', 'rosbags', 'tqdm', 'cma', 'distributed'],
        'fast': ['numba'],
        'test': ['pytest', 'pytest-timeout'],
    },
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='wmr_formation_ros maintainers',
    maintainer_email='maintainer@example.com',
    description='Formation control of wheeled mobile robots for ROS 2 Jazzy.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'wmr-formation = wmr_formation_ros.cli:main',
            'virtual_leader = wmr_formation_ros.nodes.virtual_leader:main',
            'follower_controller = '
            'wmr_formation_ros.nodes.follower_controller:main',
            'follower_team = wmr_formation_ros.nodes.follower_team:main',
            'plant_simulator = wmr_formation_ros.nodes.plant_simulator:main',
            'formation_visualizer = '
            'wmr_formation_ros.nodes.formation_visualizer:main',
            'command_guard = wmr_formation_ros.nodes.command_guard:main',
            'team_guard = wmr_formation_ros.nodes.team_guard:main',
        ],
    },
)
