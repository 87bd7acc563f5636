from setuptools import find_packages, setup

package_name = 'mpmpc_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='mpmpc maintainers',
    maintainer_email='maintainers@mpmpc.dev',
    description='The launcher (mpmpc-launch) and its monitor, the visualizer, every console script.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mpmpc-sim = mpmpc_bringup.cli:sim',
            'mpmpc-launch = mpmpc_bringup.cli:launch',
            'mpmpc-record = mpmpc_bringup.cli:record',
            'mpmpc-replay = mpmpc_bringup.cli:replay',
            'mpmpc-report = mpmpc_bringup.cli:report',
            'mpmpc-identify = mpmpc_bringup.cli:identify',
            'mpmpc-params = mpmpc_bringup.cli:params',
            'mpmpc-visualizer = mpmpc_bringup.cli:visualizer',
            'mpmpc-sweep = mpmpc_bringup.cli:sweep',
        ],
    },
)
