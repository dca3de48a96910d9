from setuptools import find_packages, setup

package_name = 'redres_recorder'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=[
        'setuptools',
        'redres_core',
        'redres_bag',
    ],
    python_requires='>=3.10',
    zip_safe=True,
    maintainer='redres maintainers',
    maintainer_email='redres@example.com',
    description=(
        'redres recorder node: records a redres graph to an MCAP bag, only from the '
        "launch's own publishers."
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'redres_recorder = redres_recorder.recorder:main',
        ],
    },
)
