from setuptools import find_packages, setup

package_name = 'mpmpc_ship_sim'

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
    description='Ship motion from the ITTC wave spectrum and parametric RAOs, plus IMU noise.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mpmpc-ship-sim = mpmpc_common.node_entry:ship_sim',
        ],
    },
)
