from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'snake_viewer'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', [f for f in glob('config/*') if os.path.isfile(f)]),
    ],
    install_requires=['setuptools', 'viser==1.1.1'],
    zip_safe=True,
    maintainer='Snake Robotics Engineering',
    maintainer_email='eng@snake-robotics.dev',
    description='Live 3D operator view in the browser (viser) of any URDF robot on the '
                "stack's topics, plus a Foxglove layout and an RViz config.",
    license='Apache-2.0',
    extras_require={'test': ['ament_flake8', 'ament_lint', 'ament_pep257', 'pytest']},
    entry_points={
        'console_scripts': [
            'viewer = snake_msgs_bridge.startup:viewer',
        ],
    },
)
