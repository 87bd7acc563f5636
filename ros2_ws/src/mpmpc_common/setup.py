from setuptools import find_packages, setup

package_name = 'mpmpc_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config',
         ['mpmpc_common/config/defaults.yaml', 'mpmpc_common/config/linear_reference.yaml']),
    ],
    package_data={package_name: ['config/*.yaml']},
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml', 'numba'],
    zip_safe=True,
    maintainer='mpmpc maintainers',
    maintainer_email='maintainers@mpmpc.dev',
    description='Platform geometry, Stewart kinematics, parameter loading and validation.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
    },
)
