"""ament_python package ``posture_generator`` (the posture core and its SolvePosture node)."""
from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'posture_generator'
here = os.path.dirname(os.path.abspath(__file__))


def _files(pattern):
    """Files matching ``pattern`` relative to this directory (empty if there are none)."""
    return sorted(os.path.relpath(p, here) for p in glob(os.path.join(here, pattern)))


data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
]
for subdir, pattern in (('launch', 'launch/*.launch.py'), ('config', 'config/*.yaml')):
    found = _files(pattern)
    if found:
        data_files.append(('share/%s/%s' % (package_name, subdir), found))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'tests', 'tests.*']),
    include_package_data=True,
    package_data={package_name: ['fastdds_service_profiles.xml']},
    data_files=data_files,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='Contact planning team',
    maintainer_email='dev@example.com',
    description='Multi-contact posture generator (Pinocchio, coal, Ipopt) and its ROS 2 node.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'posture_generator_node = posture_generator.posture_generator_node:main',
            'demo = posture_generator.demo:main',
        ],
    },
)
