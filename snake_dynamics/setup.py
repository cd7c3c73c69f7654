from glob import glob

from setuptools import find_packages, setup

package_name = 'snake_dynamics'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Snake Robotics Engineering',
    maintainer_email='eng@snake-robotics.dev',
    description='Newton-Euler dynamics with rotor inertia (pinocchio and a reference recursion), '
                'the torque node and the simulated robot.',
    license='Apache-2.0',
    extras_require={'test': ['ament_flake8', 'ament_lint', 'ament_pep257', 'pytest']},
    entry_points={
        'console_scripts': [
            'robot_node = snake_msgs_bridge.startup:robot_node',
            'torque_node = snake_msgs_bridge.startup:torque_node',
        ],
    },
)
