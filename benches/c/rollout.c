/* The transformation systems of a plain DMP rollout (nu = 1) with cached forcing
 * regressors: the same arithmetic as direx's Euler step, DOF-major and scalar.
 *   z' = a z - k_y y + (k_y g + b f),  y' = y + b z,  b = dt / tau, a = 1 - b alpha_z,
 *   k_y = b alpha_z beta_z, f = sum_i w_i g_i.
 * Every step is recorded: y, yd = z / tau and ydd = zd / tau with
 * zd = (alpha_z (beta_z (goal - y) - z) + f) / tau, column-major steps x DOF. */
#include <stddef.h>

void ROLLOUT(size_t dof, size_t k, size_t steps, const double *w, const double *start,
             const double *goal, const double *gs, double inv_tau, double dt, double alpha_z,
             double beta_z, double *pos, double *vel, double *acc) {
    double b = inv_tau * dt;
    double a = 1.0 - b * alpha_z;
    double k_y = b * alpha_z * beta_z;
    for (size_t d = 0; d < dof; d++) {
        double y = start[d], z = 0.0, g = goal[d];
        const double *wd = w + d * k;
        for (size_t n = 0; n < steps; n++) {
            const double *gn = gs + n * k;
            double f = 0.0;
            for (size_t i = 0; i < k; i++) f += wd[i] * gn[i];
            double zd = inv_tau * (alpha_z * (beta_z * (g - y) - z) + f);
            pos[d * steps + n] = y;
            vel[d * steps + n] = inv_tau * z;
            acc[d * steps + n] = zd * inv_tau;
            double drive = k_y * g + b * f;
            double z_old = z;
            z = a * z_old - k_y * y + drive;
            y += b * z_old;
        }
    }
}
