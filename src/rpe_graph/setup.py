from setuptools import find_packages, setup

package_name = 'rpe_graph'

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
    maintainer='rpe-ros maintainers',
    maintainer_email='maintainers@rpe-ros.dev',
    description='The rpe-ros graph contract: names, QoS profiles, node lifecycle.',
    license='Apache-2.0',
)
