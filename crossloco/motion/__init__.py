"""Human motion, the first stage of the data flow: motion files (BVH, HumanML3D) -> canonical skeleton -> 50 Hz
clips with the paper's human vectors (p_h, the frame table of x_h, the root path), a motion set's clips and its
held-out split, and the shipped synthetic clips. NumPy only; nothing here knows a robot.
"""
