# A goal for the f110nav navigation node: drive `distance` [m] (signed) along an arc of
# `curvature` [1/m] (+ = left), measured from the car's pose when the goal arrives.
float64 distance
float64 curvature
