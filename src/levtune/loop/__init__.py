"""The LTI toolkit, the controller blocks, the assembly of the three loop models and their analysis."""
