"""Installed import names belong to the project; ROS-free commands never import rclpy."""
import subprocess
import sys


def test_no_bare_top_level_packages_installed(tmp_path):
    # run outside the checkout: `python -m pytest` puts the cwd on sys.path
    code = ("import importlib.util as u; import tribodyn.core as c; "
            "print([n for n in ('core','ros_nodes','commands') if u.find_spec(n)], c.__name__)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["[]", "tribodyn.core"]


def test_project_names_import():
    import tribodyn.core.config
    import tribodyn.ros_nodes
    assert tribodyn.core.config.Config().operating.torque_nm == 340


def test_config_command_does_not_import_rclpy():
    code = ("import sys; from tribodyn.cli import main; main(['config','show','--json']);"
            "sys.stderr.write('RCLPY' if 'rclpy' in sys.modules else 'CLEAN')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stderr.endswith("CLEAN"), r.stderr
