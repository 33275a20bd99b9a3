"""Deployment: the closed loop split into an arm process and a controller process that talk
LCM (``lcmt_iiwa_status`` / ``lcmt_iiwa_command``, or the Panda's ``lcmt_panda_status`` /
``lcmt_panda_command``: the scenario's ``driver.messages``), so the controller can face a real
arm driver. Imports scenario, systems and core.
"""
