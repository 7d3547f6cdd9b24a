import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'jam_training'
here = os.path.dirname(os.path.abspath(__file__))


def _files(pattern):
    """Files matching pattern, relative to this directory (as setuptools expects)."""
    return sorted(p for p in glob(pattern, root_dir=here)
                  if os.path.isfile(os.path.join(here, p)))


data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
]
if _files('launch/*'):
    data_files.append(('share/' + package_name + '/launch', _files('launch/*')))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=data_files,
    zip_safe=False,
    maintainer='Jammer Project',
    maintainer_email='dev@jammer-project.org',
    description='MAPPO training, evaluation, experiments and the jam command-line tool.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'jam = jam_training.cli:main',
        ],
    },
)
