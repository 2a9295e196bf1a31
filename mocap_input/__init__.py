"""mocap_input"""
