from setuptools import find_packages, setup

package_name = 'rpe_core'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'torch', 'pyyaml', 'mcap', 'rosbags', 'zstandard',
                      'ruamel.yaml', 'h5py'],
    extras_require={'minari': ['minari']},
    zip_safe=True,
    maintainer='rpe-ros maintainers',
    maintainer_email='maintainers@rpe-ros.dev',
    description=('ROS-free learning core of rpe-ros (RPE-PER, baselines, EMCN, TD3, SAC, '
                 'bag I/O).'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'rpe-train = rpe_core.cli.train:main',
            'rpe-report = rpe_core.cli.report:main',
            'rpe-eval = rpe_core.cli.eval:main',
            'rpe-sweep = rpe_core.cli.sweep:main',
        ],
    },
)
