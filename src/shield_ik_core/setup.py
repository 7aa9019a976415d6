from glob import glob

from setuptools import find_packages, setup

package_name = 'shield_ik_core'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['config/*.yaml', 'data/*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('shield_ik_core/config/*.yaml')),
        ('share/' + package_name + '/data', glob('shield_ik_core/data/*.xml')),
    ],
    install_requires=['setuptools', 'numpy', 'PyYAML', 'scipy'],
    zip_safe=True,
    maintainer='shield_ik developers',
    maintainer_email='dev@shield-ik.invalid',
    description='Exact inverse kinematics of the shield thrust mechanism (pure Python + numpy).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'shield-ik = shield_ik_core.cli:main',
        ],
    },
)
