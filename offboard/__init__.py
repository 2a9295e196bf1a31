"""offboard"""
