"""Evaluation of trained policies: ACR, DIV, RTR per clip and split (paper Sec. 5), their report files, methods
compared over seeds with confidence intervals, and the robustness table under fixed perturbations.
"""
