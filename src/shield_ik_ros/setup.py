from glob import glob

from setuptools import find_packages, setup

package_name = 'shield_ik_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # config/paper_machine.yaml is a symlink to the core's file; setuptools copies its content.
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='shield_ik developers',
    maintainer_email='dev@shield-ik.invalid',
    description='Fixed-rate ROS 2 inverse-kinematics node for the shield thrust mechanism.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'shield_ik_node = shield_ik_ros.node:main',
            'fake_guidance = shield_ik_ros.fake_guidance:main',
            'record_setpoints = shield_ik_ros.record:main',
            'fake_hydraulics = shield_ik_ros.fake_hydraulics:main',
            'shield_steering = shield_ik_ros.steering_node:main',
            'fake_erector = shield_ik_ros.fake_erector:main',
            'record_bag = shield_ik_ros.record_bag:main',
            'fake_tunnel = shield_ik_ros.fake_tunnel:main',
        ],
    },
)
