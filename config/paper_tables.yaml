# The MSE tables as printed in the paper (rows e_x, e_y, e_theta, "Total MSE").
circle:   # Table 6
  ga:  {mse_x: 3.0332e-06, mse_y: 6.2711e-05, mse_theta: 1.1911e-05, total: 1.2911e-05}
  abc: {mse_x: 1.6586e-10, mse_y: 2.6396e-08, mse_theta: 5.7856e-08, total: 1.6446e-08}
sine:     # Table 7
  ga:  {mse_x: 2.22e-05, mse_y: 3.7281e-05, mse_theta: 6.76e-06, total: 9.8481e-05}
  abc: {mse_x: 1.9775e-05, mse_y: 2.09e-05, mse_theta: 7.37e-09, total: 5.792e-05}
