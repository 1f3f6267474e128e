"""The robot: legs, servo and body parameters, the 15 designs, and the URDF text of a design. The bottom layer:
it imports numpy only and nothing else of the package."""
