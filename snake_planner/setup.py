from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'snake_planner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', [f for f in glob('config/*') if os.path.isfile(f)]),
        ('share/' + package_name + '/config/scenes', glob('config/scenes/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Snake Robotics Engineering',
    maintainer_email='eng@snake-robotics.dev',
    description='Obstacle scenes, exact clearance with FCL, collision-free cycloidal planning '
                'and teleoperation for the snake robot.',
    license='Apache-2.0',
    extras_require={'test': ['ament_flake8', 'ament_lint', 'ament_pep257', 'pytest']},
    entry_points={
        'console_scripts': [
            'obstacle_node = snake_msgs_bridge.startup:obstacle_node',
            'planner_node = snake_msgs_bridge.startup:planner_node',
            'teleop_node = snake_msgs_bridge.startup:teleop_node',
        ],
    },
)
