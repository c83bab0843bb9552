// All built-in autodiff ops.
#pragma once

#include "autodiff/ops_elementwise.h"
#include "autodiff/ops_linalg.h"
#include "autodiff/ops_nn.h"
#include "autodiff/ops_reduce.h"
#include "autodiff/ops_shape.h"
#include "autodiff/tape.h"
