"""ament_python package: balloon_sim_ros (ROS node, commander, demo) + solver (ROS-free)."""
from glob import glob

from setuptools import setup

package_name = 'balloon_sim_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name, 'solver'],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.rviz') + glob('config/*.json')),
        ('share/' + package_name + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + package_name + '/meshes', glob('meshes/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='balloon_sim_ros maintainers',
    maintainer_email='maintainer@example.com',
    description='Balloon simulation (PBD on NVIDIA Warp) served over ROS 2 topics.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'balloon_sim = balloon_sim_ros.node:main',
            'balloon_commander = balloon_sim_ros.commander:main',
            'balloon_demo = balloon_sim_ros.demo:main',
            'balloon_replay = balloon_sim_ros.replay:main',
            'balloon_plot = balloon_sim_ros.plot:main',
            'balloon_render = balloon_sim_ros.render:main',
        ],
    },
)
