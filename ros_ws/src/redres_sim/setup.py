
from setuptools import find_packages, setup

package_name = 'redres_sim'

data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
]

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=data_files,
    install_requires=[
        'setuptools',
        'redres_core',
        'redres_ros',
    ],
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='redres maintainers',
    maintainer_email='redres@example.com',
    description=(
        'redres plant node: integrates the manipulator in lockstep and publishes /clock '
        'and /joint_states.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'redres_sim = redres_sim.sim_node:main',
        ],
    },
)
