from glob import glob

from setuptools import find_packages, setup

package_name = 'snake_msgs_bridge'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*')),
    ],
    install_requires=['setuptools', 'rosbags'],
    zip_safe=True,
    maintainer='Snake Robotics Engineering',
    maintainer_email='eng@snake-robotics.dev',
    description='Message layouts, topic names, QoS profiles, process isolation and MCAP '
                'record/replay for the snake robot stack.',
    license='Apache-2.0',
    extras_require={'test': ['ament_flake8', 'ament_lint', 'ament_pep257', 'pytest']},
    entry_points={
        'console_scripts': [
            'recorder = snake_msgs_bridge.startup:recorder',
            'replayer = snake_msgs_bridge.startup:replayer',
        ],
    },
)
