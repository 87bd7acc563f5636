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
    description='Default parameters and the offline MPC-vs-MPMPC simulator.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mpmpc-sim = mpmpc_bringup.sim_cli:main',
            'mpmpc-launch = mpmpc_bringup.launch_cli:main',
            'mpmpc-record = mpmpc_bringup.recorder_node:main',
            'mpmpc-replay = mpmpc_bringup.replay_cli:main',
            'mpmpc-report = mpmpc_bringup.report_cli:main',
            'mpmpc-identify = mpmpc_bringup.identify_cli:main',
            'mpmpc-sweep = mpmpc_bringup.sweep_cli:main',
        ],
    },
)
