from setuptools import find_packages, setup

package_name = 'mpmpc_predictor'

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
    description='Moving-average de-noising and AR (BIC order, RLS coefficients) ship-motion prediction.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mpmpc-predictor = mpmpc_common.node_entry:predictor',
        ],
    },
)
