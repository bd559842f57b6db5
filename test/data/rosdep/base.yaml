# Excerpt of github.com/ros/rosdistro at 8468e88ccd523427f9131e39d2af0938f1c298b2 2026-08-22: rosdep/base.yaml, only the entries for the keys of
# package.xml (scripts/pin_rosdep.py writes it; test/test_rosdep.py reads it).
{}
