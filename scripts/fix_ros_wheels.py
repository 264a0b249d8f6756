"""Fix the ROS 2 Jazzy wheels' exported CMake files (idempotent).

The wheels were built in a manylinux container; their `share/**/*.cmake` files name that
container's Python include dir and site-packages. CMake then refuses the imported
targets ("includes non-existent path"). Rewrite both prefixes to this interpreter's.
"""
import pathlib
import sys
import sysconfig

BUILD_INCLUDE = '/opt/python/cp311-cp311/include/python3.11'
BUILD_PURELIB = '/opt/python/cp311-cp311/lib/python3.11/site-packages'


def main(venv: str) -> int:
    paths = sysconfig.get_paths()
    replacements = {BUILD_INCLUDE: paths['include'], BUILD_PURELIB: paths['purelib']}
    fixed = 0
    for cmake_file in pathlib.Path(venv, 'share').rglob('*.cmake'):
        text = cmake_file.read_text(errors='surrogateescape')
        new = text
        for old, repl in replacements.items():
            new = new.replace(old, repl)
        if new != text:
            cmake_file.write_text(new, errors='surrogateescape')
            fixed += 1
    print(f'==> ROS wheels CMake fix: {fixed} file(s) rewritten')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else sys.prefix))
