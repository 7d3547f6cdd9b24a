from setuptools import find_packages, setup

package_name = 'jam_bag'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    zip_safe=False,
    maintainer='Jammer Project',
    maintainer_email='dev@jammer-project.org',
    description='rosbag2-compatible bags without rosbag2: library, recorder and player nodes, `jam bag`.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = jam_bag.recorder:main',
            'player = jam_bag.player:main',
        ],
    },
)
