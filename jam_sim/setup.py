import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'jam_sim'
here = os.path.dirname(os.path.abspath(__file__))


def _files(pattern):
    """Files matching pattern, relative to this directory (as setuptools expects)."""
    return sorted(p for p in glob(pattern, root_dir=here)
                  if os.path.isfile(os.path.join(here, p)))


data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
    # YAML presets: also under share/ so tools can find them via ament_index.
    ('share/' + package_name + '/presets', _files('jam_sim/presets/*.yaml')),
    ('share/' + package_name + '/presets/recipes', _files('jam_sim/presets/recipes/*.yaml')),
]
if _files('launch/*'):
    data_files.append(('share/' + package_name + '/launch', _files('launch/*')))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={package_name: ['presets/*.yaml', 'presets/recipes/*.yaml']},
    data_files=data_files,
    zip_safe=False,
    maintainer='Jammer Project',
    maintainer_email='dev@jammer-project.org',
    description='Jammer world simulator: the 2D world, sensing model, rewards, presets and the ROS 2 simulator node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'simulator = jam_sim.simulator_node:main',
        ],
    },
)
